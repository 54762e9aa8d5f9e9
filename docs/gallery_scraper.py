"""sphinx-gallery's scraper for the figures of twip-codegen's examples.

The toolkit draws on :class:`matplotlib.figure.Figure` objects without pyplot (no global figure
manager, nothing selects a backend), so sphinx-gallery's own matplotlib scraper does not see them.
This one finds the figures an example's code block left in its globals (directly, or in the dict
or list ``main()`` returned), saves each new one once, and returns the reST that shows them.
"""

from __future__ import annotations

__all__ = ["figure_scraper"]


def _figures(value, depth=0):
    from matplotlib.figure import Figure
    if isinstance(value, Figure):
        yield value
    elif depth < 2 and isinstance(value, dict):
        for item in value.values():
            yield from _figures(item, depth + 1)
    elif depth < 2 and isinstance(value, (list, tuple)):
        for item in value:
            yield from _figures(item, depth + 1)


def figure_scraper(block, block_vars, gallery_conf):
    from sphinx_gallery.scrapers import figure_rst
    paths = []
    images = block_vars["image_path_iterator"]
    for value in list(block_vars["example_globals"].values()):
        for fig in _figures(value):
            if getattr(fig, "_twip_scraped", False):
                continue
            fig._twip_scraped = True
            path = next(images)
            fig.savefig(path, dpi=90)
            paths.append(path)
    return figure_rst(paths, gallery_conf["src_dir"])
