"""Export for a game engine: a face's identity, basis textures and mixing (`semm_model.engine_export`) from its rig.

The rig's own basis (`face_basis.FaceBasis`), as the shader rig mixes it, written to files an engine reads.
"""

from __future__ import annotations

from pathlib import Path

from semm_model.face_basis import N_INPUTS, FaceBasis
from semm_model.vocabulary import CHANNELS

from . import session
from .identity_store import detailed_code
from .rig_settings import mapping, region_strengths, setting


def export_engine(ob, directory: str, components: int | None = None) -> Path:
    """`engine_export.write` for the face: its basis of `components` (None or 52: all 52, each input's own
    maps, `FaceBasis.from_code(per_input=True)`: exact, a = scale * x with no mixing), in atlases where more
    than 6 textures would hold it (`FaceBasis.atlased`), its identity at its detail size, each channel named
    by its first mapped shape key (with Channels from Deformation, every channel by its ARKit name: an engine
    sets the channel weights it infers or captures), with its region weights (`object.semm.regions`) where
    they are not all 1 (as the frame at export time has them); returns the JSON's path."""
    from semm_model import engine_export
    code = detailed_code(ob)
    basis = FaceBasis.from_code(session.model(), code, components=components, features=setting(ob, "features"),
                                per_input=components in (None, N_INPUTS)).atlased()  # in 6 textures at most
    if ob.semm.source == "DEFORMATION":
        names = {c.index: c.arkit for c in CHANNELS}
    else:
        names = {src.index: src.keys[0] for src in mapping(ob) if src.keys}
    regions, model = region_strengths(ob), session.model()
    shaped = not regions.is_default  # all 1: the export as before, no region masks
    return engine_export.write(directory, basis, code.detail, code.detail_line_weight, names,
                               mm_per_unit=setting(ob, "depth_mm"), regions=regions if shaped else None,
                               region_drive=model.change_model.region_drive if shaped and model.change_model else None)
