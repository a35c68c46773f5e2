"""Test fixtures from geovla_core.testing_fixtures: ``dataset`` (synthetic planning samples), ``backbone`` (a
tiny pure-torch backbone, not one of geovla's), ``backbone_family`` (it, registered) and one torch thread."""

from geovla_core.testing_fixtures import *  # the fixtures named in its __all__
