"""The body-model interface: what the trainer, the losses and the model sources need from a body.

Implementations (one file each): the procedural infant/adult rig (:class:`distill.body.BodyRig`,
:mod:`distill.rig_infant`; the embedded default) and MHR driven by SAM 3D Body's outputs
(:class:`distill.sam3dbody.MHRBody` on :mod:`distill.mhr`). A body is an Equinox module (its arrays
are pytree leaves, so it is passed to jit-compiled steps as an argument).

Configuration: ``[model] body = "procedural" | "mhr:ASSET_NPZ_OR_DIR"`` (:func:`student_body`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol, runtime_checkable

from jaxtyping import Array, Float

from distill.params import ParamLayout

if TYPE_CHECKING:
    from distill.body import BodyOutput


@runtime_checkable
class BodyModel(Protocol):
    """A differentiable body.

    Attributes:
        layout: the parameter layout (named slices; ``shape`` and ``scale`` are the rows the
            method keeps frozen unless ``train.train_shape_scale``).
        faces: ``[F,3]`` int triangles of ``forward``'s vertices.
        n_keypoints: keypoints ``forward`` returns (308, goliath order; MHR-70 = the first 70).
        units: of ``forward``'s outputs — ``"mm"`` for every body here (MHR's native cm are
            converted inside its ``forward``).

    ``forward(params [P]) -> distill.body.BodyOutput`` (vertices ``[V,3]``, joints ``[J,3]``,
    keypoints ``[n_keypoints,3]``, joint rotations ``[J,3,3]``, scales) in the camera frame.
    """

    layout: ParamLayout
    faces: object
    n_keypoints: int
    units: str

    def forward(self, params: Float[Array, " P"]) -> BodyOutput: ...
