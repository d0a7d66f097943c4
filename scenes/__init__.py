"""Built-in scenes (installed as ``airmesh_warp.scenes``). Each module defines ``SCENE``."""

from __future__ import annotations

from . import box_rotate_2d, mixer_2d, pile_2d, stack_compress_2d
from . import cloth_on_moving_body_3d, garment_on_body_3d, layers_drop_3d, layers_slide_3d, layers_squeeze_3d

BUILTIN = {
    m.SCENE.name: m.SCENE
    for m in (stack_compress_2d, pile_2d, box_rotate_2d, mixer_2d, layers_drop_3d, layers_squeeze_3d, cloth_on_moving_body_3d,
              garment_on_body_3d, layers_slide_3d)
}
DEFAULT_SCENE = "pile_2d"
