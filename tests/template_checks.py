"""Checks of the template head that only the tests need: finding its landmarks from the geometry (to prove
`template_face.LANDMARK_PRESET`), the visible face region, folded triangles, landmark placement errors."""

from collections import defaultdict

import numpy as np

from semm_model.face.canonical_frame import (JAW, LANDMARK_TARGETS, ThinPlateSpline, canonical_uv, signed_area,
                                        vertex_normals)
from semm_model.face.template_face import (ObjMesh, TemplateFace, _eyeballs, _front_visible, _head_tris, cylinder,
                                      project)


def _components(tris: np.ndarray, n_vertices: int) -> np.ndarray:
    """Connected-component label per triangle (triangles sharing a vertex are connected)."""
    parent = list(range(len(tris)))

    def root(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    first = np.full(n_vertices, -1)
    for t, tri in enumerate(tris):
        for vid in tri:
            if first[vid] < 0:
                first[vid] = t
            else:
                ra, rb = root(t), root(first[vid])
                if ra != rb:
                    parent[ra] = rb
    labels = defaultdict(lambda: len(labels))
    return np.array([labels[root(i)] for i in range(len(tris))])


def _first_peak(z: np.ndarray, drop: float) -> int:
    """Index of the first maximum of `z` after which it falls by more than `drop`."""
    best = 0
    for i in range(len(z)):
        if z[i] > z[best]:
            best = i
        elif z[best] - z[i] > drop:
            break
    return best


def find_landmarks(mesh: ObjMesh, targets: dict[str, np.ndarray]) -> dict[str, int]:
    """Landmark base-mesh vertex ids, found from the geometry (and two face units) of the MakeHuman mesh.

    Everything is judged in an orthographic front view (looking along -Z), with the eyeballs in place:
    - hidden faces: body faces facing away from the viewer or covered by other faces or the eyeballs. They form
      the eye openings (the lids tuck in under the eyeballs), the mouth slit (the lips curl into the mouth)
      and, with the back of the head, the face's outline;
    - eye corners 36/39/42/45 and mouth corners 48/54: the extreme-X vertices on the rim (vertices shared with
      visible faces) of those hidden regions, i.e. where the upper and lower lids (lips) meet;
    - lid points: the rim vertices nearest the vertical line through the eyeball centre (helper-*-eye
      centroid), above and below it;
    - the midline profile: visible midline vertices (x = 0) in height order. Nose tip 30 = its most forward
      point below the eyes; stomion = the highest midline vertex of the mouth slit's rim (the upper lip's
      edge); 51 / 57 = the first forward peaks of the profile above / below it; 33 = the profile point between
      30 and 51 deepest behind the chord 30-51; 27 = the deepest profile point between 30 and the brows;
      28 / 29 = the profile vertices at 1/3 and 2/3 of the height from 27 to 30;
    - 8 (chin): the midline vertex below the lower lip whose normal is closest to 45 degrees down-forward;
    - brows: 19 / 24 = the vertex that browDownRight / browDownLeft moves most, 21 / 22 = the vertex on each
      side that browInnerUp moves most (the Face Units artist's eyebrows, since the mesh carries none);
    - jaw 3-13: with the SEMM warp fitted to all of the above, the vertex of the face outline (the rim of the
      largest hidden region, below the nose tip) whose SEMM UV is nearest each canonical jaw point.
    """
    v = mesh.vertices
    head = _head_tris(mesh)
    eyes = {s: mesh.group_vertices(f"helper-{s}-eye") for s in "rl"}
    hidden = ~_front_visible(v, head, _eyeballs(mesh))
    visible_v = np.zeros(len(v), bool)
    visible_v[head[~hidden]] = True
    hid_tris = head[hidden]
    label = _components(hid_tris, len(v))
    found: dict[str, int] = {}

    def region(centre_xy, radius):
        """Vertices of the largest hidden component with faces within `radius` of `centre_xy` (in XY)."""
        near = np.linalg.norm(v[hid_tris].mean(1)[:, :2] - centre_xy, axis=1) < radius
        best = np.bincount(label[near]).argmax()
        return np.unique(hid_tris[label == best])

    for side, (outer, inner, up, low) in {"r": ("36", "39", "upper_lid_r", "lower_lid_r"),
                                          "l": ("45", "42", "upper_lid_l", "lower_lid_l")}.items():
        centre = v[eyes[side]].mean(0)
        radius = np.linalg.norm(v[eyes[side]] - centre, axis=1).mean()
        ring = region(centre[:2], radius)
        rim = ring[visible_v[ring]]
        lateral = np.sign(centre[0])
        found[outer] = int(rim[np.argmax(lateral * v[rim, 0])])
        found[inner] = int(rim[np.argmin(lateral * v[rim, 0])])
        cx = np.abs(v[rim, 0] - centre[0])
        above = v[rim, 1] > centre[1]
        found[up] = int(rim[above][np.argmin(cx[above])])
        found[low] = int(rim[~above][np.argmin(cx[~above])])

    mid = np.flatnonzero(visible_v & (np.abs(v[:, 0]) < 1e-6))
    eye_y = min(v[e, 1].mean() for e in eyes.values())
    below_eyes = mid[v[mid, 1] < eye_y]
    tip = below_eyes[np.argmax(v[below_eyes, 2])]
    found["30"] = int(tip)
    eye_gap = abs(v[eyes["l"], 0].mean() - v[eyes["r"], 0].mean())  # pupil distance, 6.2 cm
    mouth = region(np.array([0.0, v[tip, 1] - 0.5 * eye_gap]), 0.5 * eye_gap)  # the hidden region under the nose
    lips = mouth[visible_v[mouth]]  # the slit's rim
    found["48"] = int(lips[np.argmin(v[lips, 0])])
    found["54"] = int(lips[np.argmax(v[lips, 0])])
    slit = lips[np.abs(v[lips, 0]) < 1e-6]
    stomion = slit[np.argmax(v[slit, 1])]
    found["stomion"] = int(stomion)
    prof = mid[np.argsort(-v[mid, 1])]  # forehead to chin
    up_part = prof[v[prof, 1] > v[stomion, 1]][::-1]  # stomion upwards
    ls = up_part[_first_peak(v[up_part, 2], 0.01)]
    found["51"] = int(ls)
    down = prof[v[prof, 1] < v[stomion, 1]]
    found["57"] = int(down[_first_peak(v[down, 2], 0.01)])
    seg = prof[(v[prof, 1] < v[tip, 1]) & (v[prof, 1] > v[ls, 1])]
    chord = v[ls, 1:] - v[tip, 1:]
    depth = np.cross(chord, v[seg, 1:] - v[tip, 1:]) / np.linalg.norm(chord)  # (y, z): > 0 behind the chord
    found["33"] = int(seg[np.argmax(depth)])

    for name, key in (("19", "browDownRight"), ("24", "browDownLeft")):
        found[name] = int(np.argmax(np.linalg.norm(targets[key], axis=1)))
    inner_up = np.linalg.norm(targets["browInnerUp"], axis=1)
    found["21"] = int(np.argmax(np.where(v[:, 0] < 0, inner_up, -1)))
    found["22"] = int(np.argmax(np.where(v[:, 0] > 0, inner_up, -1)))
    brow_y = 0.5 * (v[found["19"], 1] + v[found["24"], 1])
    bridge = prof[(v[prof, 1] > v[tip, 1]) & (v[prof, 1] < brow_y)]
    nasion = bridge[np.argmin(v[bridge, 2])]
    found["27"] = int(nasion)
    for name, f in (("28", 1 / 3), ("29", 2 / 3)):
        y = v[nasion, 1] + f * (v[tip, 1] - v[nasion, 1])
        found[name] = int(bridge[np.argmin(np.abs(v[bridge, 1] - y))])

    head_v = np.unique(head)
    all_mid = head_v[np.abs(v[head_v, 0]) < 1e-6]
    normals = vertex_normals(v, head)
    ll = found["57"]
    chin = all_mid[(v[all_mid, 1] < v[ll, 1]) & (v[all_mid, 2] > v[ll, 2] - 0.3) & ~np.isin(all_mid, mouth)]
    found["8"] = int(chin[np.argmax(normals[chin] @ np.array([0.0, -1.0, 1.0]) / np.sqrt(2))])

    outline = np.unique(hid_tris[label == np.bincount(label).argmax()])
    outline = outline[visible_v[outline] & (v[outline, 1] < v[tip, 1])]
    centre_z, radius = cylinder(mesh)
    ids = np.array(list(found.values()))
    warp = ThinPlateSpline(project(v[ids], centre_z, radius), np.array([canonical_uv(k) for k in found]))
    outline_uv = warp(project(v[outline], centre_z, radius))
    for k in JAW:
        found[k] = int(outline[np.argmin(np.linalg.norm(outline_uv - canonical_uv(k), axis=1))])
    return {k: found[k] for k in LANDMARK_TARGETS}


def face_region(face: TemplateFace) -> np.ndarray:
    """Mask of `face.triangles()` that form the visible face: seen in a front view (eyeballs in place) and
    with all three SEMM UVs inside the canonical frame."""
    tris = face.triangles()
    uv = face.semm_uv[tris]
    return _front_visible(face.vertices, tris, face.eyeballs) & ((uv >= 0) & (uv <= 1)).all((1, 2))


def folded_triangles(face: TemplateFace) -> np.ndarray:
    """Indices of face-region triangles whose SEMM UV area has the opposite sign to their projection's."""
    tris = face.triangles()
    flip = np.sign(signed_area(face.semm_uv, tris)) != np.sign(signed_area(face.projected, tris))
    return np.flatnonzero(face_region(face) & flip)


def landmark_errors_px(face: TemplateFace) -> dict[str, float]:
    """Distance in pixels (256 x 256 frame) from each landmark vertex's SEMM UV to its canonical position."""
    return {k: float(np.linalg.norm(face.semm_uv[i] - canonical_uv(k)) * 256) for k, i in face.landmarks.items()}
