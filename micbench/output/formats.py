"""The figure formats micbench writes, apart from the figures themselves: naming one costs no matplotlib import."""

from __future__ import annotations

__all__ = ["FIGURE_FORMATS", "figure_formats"]

#: the file formats a figure is written in (``--format``): a raster for the screen, vectors for a paper
FIGURE_FORMATS = ("png", "pdf", "svg")


def figure_formats(formats):
    """``formats`` (a format name or an iterable of them) as a tuple in the order given, each once.

    Raises
    ------
    ValueError
        A format not in :data:`FIGURE_FORMATS`, or none at all (naming the allowed ones).
    """
    names = (formats,) if isinstance(formats, str) else tuple(formats)
    bad = [f for f in names if f not in FIGURE_FORMATS]
    if bad or not names:
        raise ValueError(f"figure format must be one of {', '.join(FIGURE_FORMATS)}, got "
                         + (", ".join(repr(f) for f in bad) if bad else "none"))
    return tuple(dict.fromkeys(names))
