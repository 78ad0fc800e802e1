"""Issue 29's points 3-4 at their sources: no lumps growing with age between the lines, no box between the
brows, no cell grid in the change (measures: `semm_model.training.look`)."""

import numpy as np
import pytest

from semm_model import DetailModel, vocabulary
from semm_model import key_names
from semm_model.identity import IdentityMaps
from semm_model.teacher import procedural as P
from semm_model.teacher.sampling import sample_identity
from semm_model.teacher.skin import face_mask
from semm_model.training import look
from semm_model.training.fit_change import anatomy_change

FROWN = {"browDownLeft": 1.0, "browDownRight": 1.0}


@pytest.fixture(scope="module")
def model():
    return DetailModel.load()


def test_a_generated_face_grows_no_lumps_with_age(model):
    """Off-line cheek and chin relief at 2-8 mm: at 70 at most 1.3x that at 30 and at most 35 um (issue 29).
    Before: 17.8 um at 30, 31.2 at 70 (1.75x): the age part deepened the whole map, lumps included."""
    code = model.encode_identity(IdentityMaps.generated(3, 30.0, features=0.0, size=1024))
    support = code.displacement != 0
    young = look.lump_relief_um(model.frame(code), code.lines, support)
    old = look.lump_relief_um(model.frame(code, None, 70.0, features=0.0), code.lines, support)
    assert old <= 1.3 * young and old <= 35.0, (young, old)


def test_the_teachers_fine_lines_stay_fine_at_70():
    """The teacher's own face at 70 against 30, same measure: its 40-100 fine lines reached 1.2 mm deep at
    70 and doubled the relief between the lines (18 -> 35 um for seed 3)."""
    z = np.zeros(vocabulary.N_CHANNELS, np.float32)
    for seed in (3, 5):
        person = sample_identity(np.random.default_rng(seed))
        lines = P.lifetime_lines(person, 30.0)
        relief = [look.lump_relief_um(P.render(person, z, a, features=0.0, fine=0.0)[0], lines,
                                      face_mask(person.edge_jitter)) for a in (30.0, 70.0)]
        assert relief[1] <= 1.3 * relief[0], (seed, relief)


def test_the_teachers_frown_cuts_no_box_between_the_brows():
    """The anatomy's mean frown change has no straight edge along a row between the brows (its glabella lines
    ended bluntly on the same rows: 2.8-3.8 before, against the map turned 30 or 45 degrees)."""
    skin, _ = anatomy_change()
    frown = np.tensordot(key_names.expression_vector(FROWN), skin, 1)
    for length in (16, 32):
        for angle in (30.0, 45.0):
            assert look.row_edge_ratio(frown, look.glabella_box(), length, angle) < 2.0, (length, angle)


def test_the_models_frown_cuts_no_box_between_the_brows(model):
    """The same for the model's frown change on a generated face (what the rig shows)."""
    code = model.encode_identity(IdentityMaps.generated(3, 30.0, features=0.0))
    change = model.change(code, FROWN, 64.0, features=0.0)
    for length in (16, 32):
        for angle in (30.0, 45.0):
            assert look.row_edge_ratio(change, look.glabella_box(), length, angle) < 2.0, (length, angle)


def test_the_person_parts_follow_no_cell_grid(model):
    """The person fields' slope jumps are not stronger on any phase of the 4-px cell grid (bilinear cells:
    2.67 and 1.95 in a frown at 64; shading drew them as straight axis-aligned edges)."""
    code = model.encode_identity(IdentityMaps.generated(3, 30.0, features=0.0))
    fields = model.fields(code, FROWN, 64.0, features=0.0)
    assert look.cell_grid_ratio(fields[0]) < 1.3
    assert look.cell_grid_ratio(fields[1]) < 1.7 and look.cell_grid_ratio(fields[2]) < 1.3


def test_the_measures_see_what_they_measure():
    """The box measure sees a box; the grid measure a bilinear grid (guards the tests above against a measure
    that cannot fail)."""
    x = np.zeros((256, 256), np.float32)
    x[60:80, 112:144] = -0.05
    x = x + 0.01 * np.random.default_rng(0).standard_normal(x.shape).astype(np.float32)
    from semm_model.maps.image_ops import gaussian_blur
    box = gaussian_blur(x, 1.0)
    assert look.row_edge_ratio(box, look.glabella_box(), 16, 30.0) > 3.0
    from semm_model.maps.detail_maps import upsample
    cells = np.random.default_rng(1).standard_normal((64, 64)).astype(np.float32)
    assert look.cell_grid_ratio(upsample(cells, 256)) > 2.0
