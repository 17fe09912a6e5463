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


def save(figure, path: str, dpi: int) -> None:
    """Write a figure and free it (pyplot keeps every open figure otherwise)."""
    import matplotlib.pyplot as plt
    try:
        figure.savefig(path, dpi=dpi)
    finally:
        plt.close(figure)


def state_tex(label: str) -> str:
    """A state label as the paper writes it: `s^{01}` rendered as math, s with superscript."""
    return f"${label}$" if label.startswith("s^{") else label


TARGET_STYLE = {"marker": "o", "color": "tab:green", "s": 40}
PLAN_STYLE = {"marker": "x", "color": "tab:orange", "s": 40}
SNAP_STYLE = {"+": ("v", "tab:red", "snap out (+)"), "-": ("^", "tab:blue", "snap in (-)")}
