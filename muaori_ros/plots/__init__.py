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


# Sizes a paper prints a figure at (inches): one column, two columns.
SINGLE_COLUMN_IN = 3.5
DOUBLE_COLUMN_IN = 7.0


def paper_style():
    """rcParams for a figure read at print size: 8 pt text, thin lines (a context manager)."""
    import matplotlib
    return matplotlib.rc_context({
        "font.size": 8, "axes.titlesize": 8, "axes.labelsize": 8, "legend.fontsize": 7,
        "xtick.labelsize": 7, "ytick.labelsize": 7, "figure.titlesize": 9,
        "axes.linewidth": 0.6, "lines.linewidth": 1.0, "grid.linewidth": 0.3,
        "xtick.major.width": 0.6, "ytick.major.width": 0.6, "legend.framealpha": 0.9,
        "savefig.dpi": 300, "figure.dpi": 100, "mathtext.default": "regular"})


def overlapping_texts(figure) -> list[tuple[str, str]]:
    """Pairs of visible texts of a drawn figure whose boxes overlap (matplotlib's own
    bounding boxes, at the figure's size): titles, axis labels, tick labels, legend entries,
    annotations; and texts cut by the figure's edge (paired with "the figure's edge"). A
    figure fit to print has none."""
    from matplotlib.text import Text

    with paper_style():      # ticks are made at draw time, in the style they are saved in
        figure.canvas.draw()
    renderer = figure.canvas.get_renderer()
    hidden = set()     # texts that exist but are not drawn
    for axes in figure.axes:
        for axis in axes._axis_map.values():
            if not axes.axison:           # a panel drawn without axes
                hidden.update(map(id, axis.get_ticklabels(which="both")))
                hidden.add(id(axis.label))
                continue
            low, high = sorted(axis.get_view_interval())
            for tick in axis.get_major_ticks() + axis.get_minor_ticks():
                if not low - 1e-9 * (high - low) <= tick.get_loc() <= high + 1e-9 * (high - low):
                    hidden.update((id(tick.label1), id(tick.label2)))   # outside the view
    boxes = []
    for text in figure.findobj(Text):
        if not text.get_visible() or not text.get_text().strip() or id(text) in hidden:
            continue
        if text.axes is not None and not text.axes.get_visible():
            continue
        box = text.get_window_extent(renderer)
        if box.width > 0 and box.height > 0:
            boxes.append((text.get_text(), box, id(text)))
    # a legend's frame hides what is under it: it counts as one box (its own texts aside)
    from matplotlib.legend import Legend
    own: dict[int, int] = {}
    for legend in figure.findobj(Legend):
        if legend.get_visible() and legend.get_frame_on():
            boxes.append((f"legend ({legend.get_texts()[0].get_text() if legend.get_texts() else ''})",
                          legend.get_window_extent(renderer), id(legend)))
            own.update({id(t): id(legend) for t in legend.get_texts()})
            if legend.get_title().get_text():
                own[id(legend.get_title())] = id(legend)
    page = figure.bbox
    clipped = [(text, "the figure's edge") for text, box, _ in boxes
               if box.x0 < page.x0 - 1 or box.x1 > page.x1 + 1 or box.y0 < page.y0 - 1
               or box.y1 > page.y1 + 1]
    return clipped + [(a, b) for i, (a, box_a, ia) in enumerate(boxes) for b, box_b, ib in boxes[i + 1:]
                      if own.get(ia) != ib and own.get(ib) != ia and box_a.overlaps(box_b)]


def drop_overlapping_labels(figure, labels) -> None:
    """Hide each of `labels` (point labels, in order of importance) whose box overlaps a
    text already shown: at print size a crowded cluster keeps the labels that fit, and the
    legend keys the rest."""
    from matplotlib.text import Text

    figure.canvas.draw()
    renderer = figure.canvas.get_renderer()
    candidates = {id(label) for label in labels}
    shown = [t.get_window_extent(renderer) for t in figure.findobj(Text)
             if id(t) not in candidates and t.get_visible() and t.get_text().strip()
             and (t.axes is None or t.axes.axison or t in t.axes.texts)]
    for label in labels:
        box = label.get_window_extent(renderer)
        if any(box.overlaps(other) for other in shown):
            label.set_visible(False)
        else:
            shown.append(box)


def top_view_limits(axes, points_xy, margin: float = 1.15, least_mm: float = 2.0) -> None:
    """Square limits around the points and the base centre (0, 0), one scale on both axes:
    a tip seen from above, as far off in x as it is in y."""
    import numpy as np

    both = np.vstack([np.asarray(points_xy, float).reshape(-1, 2), np.zeros((1, 2))])
    low, high = both.min(axis=0), both.max(axis=0)
    half = max(float(np.max(high - low)) / 2, least_mm) * margin
    centre = (low + high) / 2
    axes.set_xlim(centre[0] - half, centre[0] + half)
    axes.set_ylim(centre[1] - half, centre[1] + half)
    axes.set_aspect("equal")
