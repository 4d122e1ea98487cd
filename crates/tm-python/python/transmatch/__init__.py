"""Shape registration in the time of transformers: deform one 3D shape onto another, match
scans, evaluate on pair sets, from numpy arrays. The library behind the `transmatch` CLI."""
from ._transmatch import Registrar, __version__, evaluate, read_shape, write_shape

__all__ = ["Registrar", "read_shape", "write_shape", "evaluate", "__version__"]
