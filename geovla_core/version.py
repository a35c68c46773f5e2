"""Version numbers of the distribution and of the plugin API.

``API_VERSION`` is what plugins declare compatibility against (``geovla_api = ">=1.0,<2"``). It changes
major version only when a hook spec or the planner contract changes incompatibly.
"""

__version__ = "0.1.0"
API_VERSION = "1.0"
