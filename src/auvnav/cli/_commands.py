"""Imports every command module so that each registers itself on the app (one line per module)."""

# ruff: noqa: I001  (keep one import line per command module, so parallel additions never collide)

from . import config_cmd  # noqa: F401
from . import validate  # noqa: F401
from . import import_real  # noqa: F401
from . import homography  # noqa: F401
from . import eval_cmd  # noqa: F401
from . import report_cmd  # noqa: F401
from . import run  # noqa: F401
from . import demo  # noqa: F401
from . import simulate  # noqa: F401
from . import import_sonar  # noqa: F401
from . import merge_cmd  # noqa: F401
from . import export_cmd  # noqa: F401
from . import campaign_cmd  # noqa: F401
