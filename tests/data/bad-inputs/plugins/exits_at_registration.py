import sys
from geovla_core import hookimpl
geovla_api = '>=1.0,<2'

@hookimpl
def geovla_register_planners(register):
    sys.exit(0)
