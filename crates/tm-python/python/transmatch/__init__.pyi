"""Type stubs of the transmatch extension."""
from os import PathLike
from typing import Any, Optional, Tuple, Union

import numpy as np
import numpy.typing as npt

_Path = Union[str, PathLike]
_Points = npt.ArrayLike

__version__: str

class Registrar:
    """Registration and matching with a TransMatching model (the shipped default if `model` is None)."""

    def __init__(
        self,
        model: Optional[_Path] = None,
        device: str = "cpu",
        decoding: str = "anchored",
        seed: int = 0,
        up: str = "y",
        orient: str = "facing",
        search_model: Optional[_Path] = None,
    ) -> None:
        """`up`: "x", "y", "z" or "auto" (unknown up: any 3D rotation searched). `orient`:
        "facing" (any turn about the up axis), "any" or "as-given". `search_model`: a checkpoint
        the orientation search uses instead of `model`."""
    def register(
        self,
        source: _Points,
        target: _Points,
        refine: int = 0,
        source_faces: Optional[npt.ArrayLike] = None,
        target_faces: Optional[npt.ArrayLike] = None,
        surface_fit: bool = False,
    ) -> npt.NDArray[np.floating]:
        """`source` [n, 3] deformed onto `target` [m, 3]: [n, 3] float32 (float64 when the
        target lies far from the origin for its size, as map coordinates do). `surface_fit`
        (both faces needed): the source's surface then fitted onto the target's."""
    def match(
        self,
        a: _Points,
        b: _Points,
        bidirectional: bool = True,
        refine: int = 0,
        a_faces: Optional[npt.ArrayLike] = None,
        b_faces: Optional[npt.ArrayLike] = None,
        zoomout: int = 0,
        surface_fit: bool = True,
    ) -> npt.NDArray[np.int64]:
        """Row i: the index in `b` of the point matching point i of `a`; [n_a] int64. With both
        shapes' triangles ([m, 3] indices), the bidirectional map also compares surface normals.
        `zoomout` K > 0 refines the map with ZoomOut up to K eigenfunctions (the CLI's
        `--zoomout K`; with the bidirectional map only the points the registrations disagree on,
        or agree on against geodesic landmarks, move, those whose match is grossly wrong first
        rematched by the landmarks, and with both shapes' triangles A's surface then fitted onto
        B as rigidly as possible unless `surface_fit` is False)."""
    def latents(self, target: _Points) -> npt.NDArray[np.float32]:
        """The encoder's latents of `target`: [n_latents, d_model] float32."""

def read_shape(path: _Path) -> Tuple[npt.NDArray[np.floating], Optional[npt.NDArray[np.int64]]]:
    """(points [n, 3] float32, or float64 for a shape far from the origin for its size, faces
    [m, 3] int64 or None)."""

def write_shape(path: _Path, points: _Points, faces: Optional[npt.ArrayLike] = None) -> None:
    """Writes in the format of `path`'s extension, atomically."""

def evaluate(set_dir: _Path, model: Optional[_Path] = None, refine: int = 0, limit: Optional[int] = None, seed: int = 0) -> dict[str, Any]:
    """The CLI's `eval` aggregate on a pair set (mean geodesic error, Chamfer, …)."""
