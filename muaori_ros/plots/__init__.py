"""Figures for people (matplotlib, optional extra `plot`); nothing here is needed to compute."""


def pyplot():
    """matplotlib.pyplot on the non-interactive Agg backend, with a clear error if missing."""
    from ..errors import MuaoriError
    try:
        import matplotlib
    except ImportError as exc:
        raise MuaoriError("plots need matplotlib: pip install 'muaori_ros[plot]'") from exc
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt
