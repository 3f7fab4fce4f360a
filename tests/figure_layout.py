"""What every figure of stratagem must pass to be read at 100% (used by test_plots_figure).

``layout_problems(fig)`` draws the figure with the renderer of its canvas and
lists, in words, each text that runs past the figure, each pair of texts that
overlap, each label inside an axes that runs past that axes, legend text
smaller than the axis labels, a colour bar without a label, and a shaded band
that no legend names.
"""

from __future__ import annotations

from unittest import mock

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import FillBetweenPolyCollection
from matplotlib.font_manager import FontProperties
from matplotlib.legend import Legend
from matplotlib.text import Text

PAD = 1.0  # pixels of slack: anti-aliased edges of neighbours may touch
EDGE = 2.0  # pixels a text keeps from the figure's edge (glyphs overhang their boxes a little)


def drawn_texts(fig) -> list[Text]:
    """The text artists that drawing ``fig`` draws (visible, not empty), in drawing order."""
    if not isinstance(fig.canvas, FigureCanvasAgg):
        FigureCanvasAgg(fig)
    seen: list[Text] = []
    original = Text.draw

    def spy(self, renderer):
        if self.get_visible() and self.get_text().strip() and self not in seen:
            seen.append(self)
        return original(self, renderer)

    with mock.patch.object(Text, "draw", spy):
        fig.canvas.draw()
    return seen


def _name(t: Text) -> str:
    return repr(t.get_text()[:40])


def _overlap(a, b) -> bool:
    return min(a.x1, b.x1) - max(a.x0, b.x0) > PAD and min(a.y1, b.y1) - max(a.y0, b.y0) > PAD


def _outside(box, outer) -> bool:
    return (box.x0 < outer.x0 - PAD or box.x1 > outer.x1 + PAD or box.y0 < outer.y0 - PAD
            or box.y1 > outer.y1 + PAD)


def _legends(fig) -> list[Legend]:
    return [*fig.legends, *(a.get_legend() for a in fig.axes if a.get_legend() is not None)]


def layout_problems(fig) -> list[str]:
    texts = drawn_texts(fig)
    renderer = fig.canvas.get_renderer()
    boxes = [t.get_window_extent(renderer) for t in texts]
    problems = []
    for t, b in zip(texts, boxes, strict=True):
        if _outside(b, fig.bbox.padded(-EDGE - PAD)):
            problems.append(f"{_name(t)} runs past the figure ({b} vs {fig.bbox})")
    for i in range(len(texts)):
        for j in range(i + 1, len(texts)):
            if _overlap(boxes[i], boxes[j]):
                problems.append(f"{_name(texts[i])} overlaps {_name(texts[j])}")
    for ax in fig.axes:
        for t in ax.texts:
            if t in texts and _outside(t.get_window_extent(renderer), ax.bbox):
                problems.append(f"{_name(t)} runs past its axes")
    label_size = max([a.xaxis.label.get_size() for a in fig.axes if a.get_xlabel()]
                     + [a.yaxis.label.get_size() for a in fig.axes if a.get_ylabel()]
                     + [FontProperties(size="medium").get_size_in_points()])
    for legend in _legends(fig):
        for t in [*legend.get_texts(), legend.get_title()]:
            if t.get_text() and t.get_size() < label_size - 1e-9:
                problems.append(f"legend text {_name(t)} is {t.get_size():g} pt, smaller than "
                                f"the axis labels ({label_size:g} pt)")
    for ax in fig.axes:
        bar = getattr(ax, "_colorbar", None)
        if bar is not None and not (ax.get_ylabel() or ax.get_xlabel()):
            problems.append("a colour bar without a label")
    legend_words = " ".join(t.get_text() for lg in _legends(fig) for t in lg.get_texts())
    for ax in fig.axes:
        banded = any(isinstance(c, FillBetweenPolyCollection) for c in ax.collections)
        if banded and "band" not in legend_words:
            problems.append(f"axes {ax.get_title()!r}: a shaded band no legend explains")
    return problems
