"""The gallery's image scraper: the examples save their plots as PNG files (they are
scripts a user runs from a shell), so after each code block the files it wrote into the
working directory are moved into the gallery's image folder and shown."""

import shutil
import time
from pathlib import Path

from sphinx_gallery.scrapers import figure_rst

# only files written during this build are taken (a plot left in examples/ by an earlier
# run from the shell is not)
_BUILD_START = time.time()


def written_png_scraper(block, block_vars, gallery_conf):
    """Move the PNG files a block wrote in the current directory into the gallery and
    return the reST that shows them (the sphinx-gallery scraper interface)."""
    images = []
    seen = block_vars.setdefault("_spheral_seen_png", set())
    for png in sorted(Path.cwd().glob("*.png")):
        if png in seen or png.stat().st_mtime < _BUILD_START:
            continue
        seen.add(png)
        target = Path(next(block_vars["image_path_iterator"]))
        shutil.move(str(png), target)
        images.append(str(target))
    if images:
        # the figures behind the files are the same plots: not scraped a second time
        import matplotlib.pyplot as plt

        plt.close("all")
    return figure_rst(images, gallery_conf["src_dir"])
