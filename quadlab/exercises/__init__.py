"""Self-checks for the notebooks' exercises.

Each ``check_...(answer)`` prints "Right." (and returns True) or a hint (and returns False). It
never prints the answer. One module per notebook; all checks are re-exported here.
"""

from ._feedback import Feedback

__all__ = ["Feedback"]
