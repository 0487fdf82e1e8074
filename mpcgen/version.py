"""The version of mpcgen, a leaf every module may import (the banner of generated files, the manifest)."""

__version__ = "0.1.0"
