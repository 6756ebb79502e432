"""The version of spheral (distribution ``pyspheral``): the one source of it.

``pyproject.toml`` reads it for the distribution's metadata; the plugin distributions in
``plugins/`` require ``pyspheral`` at a version of this series.
"""

__version__ = "0.1.0"
