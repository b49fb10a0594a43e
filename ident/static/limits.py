"""Condition-number limits of the static fit's displacement design (shared by the fit and its variants)."""

__all__ = ["COND_WARN", "COND_RANK"]

#: Condition number of the displacement design above which a ConditioningWarning is issued
#: (two directions less than about 4 deg apart).
COND_WARN = 30.0
#: Condition number above which the design is treated as rank deficient. Measured displacements
#: are never exactly collinear (encoder noise of a few micrometres against millimetre steps gives
#: condition numbers of thousands), so the test is relative, not exact.
COND_RANK = 1e3
