"""quadlab: the support package of a Jupyter course on NMPC for a quadcopter."""

from .params import MPCConfig, QuadParams


def fly(scenario, plant=None, t_end=None, preset="default", progress=False):
    """Fly a scenario with the full stack; see :func:`quadlab.presets.fly`."""
    from .presets import fly as _fly

    return _fly(scenario, plant, t_end, preset, progress)


__all__ = ["MPCConfig", "QuadParams", "fly"]
__version__ = "0.1.0"
