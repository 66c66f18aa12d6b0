"""The ``deep3dface-mat`` pose format: Deep3DFaceRecon coefficients in a MATLAB ``.mat``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from analysis.core.errors import PoseError
from analysis.core.rotations import axis_rotation, matrix_to_euler
from analysis.corpus.formats.base import PoseData, PoseFormat
from analysis.corpus.framerate import positive_fps

__all__ = ["Deep3dFaceMatFormat"]


class Deep3dFaceMatFormat(PoseFormat):
    """Deep3DFaceRecon coefficients in a MATLAB ``.mat``: ``coeff`` (T, 257), angles at 224:227.

    The layout is identity 0:80, expression 80:144, texture 144:224, **angles 224:227
    (radians, about x, y, z)**, lighting 227:254, translation 254:257 (the StyleTalk / PIRenderer
    files); per-image Deep3DFaceRecon output with an ``angle`` (T, 3) array is read too.
    Axes: Deep3DFaceRecon rotates the BFM face (x to the viewer's right, y up, z toward the
    camera, which sits on +z looking down −z) by ``Rz(z)·Ry(y)·Rx(x)`` (its
    ``compute_rotation``, applied as ``shape @ rotᵀ``): that is the project's convention
    exactly, so pitch, yaw, roll = the three angles in degrees. Monocular model fitting, so
    the angles are relative to the camera-facing pose, not to a neutral reference frame.
    Choice: 30 fps (the StyleTalk samples' rate) unless the manifest gives ``fps``.
    """

    name = "deep3dface-mat"
    options = {"fps": 30.0}
    suffixes = ()

    def read(self, path: Path, *, fps=30.0) -> PoseData:
        import scipy.io  # late: a ~0.2 s import that only this format needs
        fps = positive_fps(fps, path, "pose option fps")
        try:
            mat = scipy.io.loadmat(str(path))
        except NotImplementedError:
            raise PoseError(f"Deep3DFaceRecon mat {path} is a MATLAB v7.3 (HDF5) file; "
                            "re-save it with scipy.io.savemat or MATLAB's save -v7") from None
        except (OSError, ValueError, TypeError) as exc:
            raise PoseError(f"Deep3DFaceRecon mat {path} is not a readable .mat file "
                            f"({exc})") from None
        if "coeff" in mat:
            c = np.asarray(mat["coeff"], dtype=np.float64)
            if c.ndim != 2 or c.shape[1] != 257:
                raise PoseError(f"Deep3DFaceRecon mat {path}: coeff has shape {c.shape}, "
                                "expected (n_frames, 257) (angles at columns 224:227)")
            rad = c[:, 224:227]
        elif "angle" in mat:
            rad = np.asarray(mat["angle"], dtype=np.float64)
            if rad.ndim != 2 or rad.shape[1] != 3:
                raise PoseError(f"Deep3DFaceRecon mat {path}: angle has shape {rad.shape}, "
                                "expected (n_frames, 3)")
        else:
            keys = [k for k in mat if not k.startswith("__")]
            raise PoseError(f"Deep3DFaceRecon mat {path} has neither 'coeff' (T, 257) nor "
                            f"'angle' (T, 3) (it has {', '.join(keys) or 'nothing'}); "
                            "is it a Deep3DFaceRecon output (format: deep3dface-mat)?")
        if len(rad) < 2:
            raise PoseError(f"Deep3DFaceRecon mat {path} has {len(rad)} frame(s); need >= 2")
        if not np.all(np.isfinite(rad)):
            raise PoseError(f"Deep3DFaceRecon mat {path}: angles contain NaN/inf")
        # Convert through the matrix so the output range matches matrix_to_euler's.
        R = (axis_rotation("Z", rad[:, 2]) @ axis_rotation("Y", rad[:, 1])
             @ axis_rotation("X", rad[:, 0]))
        return PoseData(matrix_to_euler(R), fps, np.ones(len(rad), bool))
