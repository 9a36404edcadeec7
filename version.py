"""The toolkit's version, from the installed package's metadata: one leaf every record imports.

A module deep in the tree that stamps a file with the version imports it from here, not from the
package root (whose ``__init__`` imports nothing heavy, but is the top of the tree, not a leaf).
"""

from __future__ import annotations

from importlib import metadata

try:
    __version__ = metadata.version("fuzzimp")
except metadata.PackageNotFoundError:  # a checkout used without installing it
    __version__ = "0+unknown"

__all__ = ["__version__"]
