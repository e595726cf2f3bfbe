"""Helpers of the figure tests."""

from __future__ import annotations


def with_gid(ax, gid: str) -> list:
    """The artists of ``ax`` tagged with ``gid`` (see the ``GID_*`` names of quadlab.plotting)."""
    return [a for a in ax.get_children() if a.get_gid() == gid]
