"""springlike.reports: figures, reports and the command line (the top of the import graph).

Public names load their module on first use (`protocols.lazy`).
"""

from protocols.lazy import lazy_exports

_EXPORTS = {
    "main": ".cli",
    "build_parser": ".cli",
    "run_demo": ".demo",
    "DemoResult": ".demo",
    "DEMO_POSTURE_DEG": ".demo",
    "plot_stiffness_ellipse": ".plots",
    "group_statistics": ".groups",
}
__all__ = list(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
