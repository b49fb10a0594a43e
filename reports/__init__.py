"""springlike.reports: figures, reports and the command line (the top of the import graph)."""

from .cli import build_parser, main
from .demo import DEMO_POSTURE_DEG, DemoResult, run_demo
from .plots import plot_stiffness_ellipse

__all__ = ["main", "build_parser", "run_demo", "DemoResult", "DEMO_POSTURE_DEG", "plot_stiffness_ellipse"]
