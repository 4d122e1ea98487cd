"""The Python package against the CLI: identical registrations, clear errors, threads."""
import os
import pathlib
import subprocess
import threading

import numpy as np
import pytest

import transmatch

ROOT = pathlib.Path(__file__).resolve().parents[3]
DEMO = ROOT / "models" / "demo"
CLI = os.environ.get("TRANSMATCH_BIN", str(ROOT / "target" / "debug" / "transmatch"))


@pytest.fixture(scope="module")
def demo():
    a, _ = transmatch.read_shape(str(DEMO / "A.ply"))
    b, _ = transmatch.read_shape(str(DEMO / "B.ply"))
    return a, b


@pytest.fixture(scope="module")
def registrar():
    return transmatch.Registrar()


def test_register_and_match_equal_the_cli(demo, registrar, tmp_path):
    a, b = demo
    registered = registrar.register(a, b)
    assert registered.shape == a.shape and registered.dtype == np.float32
    out = tmp_path / "reg.ply"
    subprocess.run([CLI, "register", str(DEMO / "A.ply"), str(DEMO / "B.ply"), "-o", str(out)], check=True, capture_output=True)
    cli_points, _ = transmatch.read_shape(str(out))
    np.testing.assert_array_equal(registered, cli_points)
    _, fa = transmatch.read_shape(str(DEMO / "A.ply"))
    _, fb = transmatch.read_shape(str(DEMO / "B.ply"))
    m = registrar.match(a, b, a_faces=fa, b_faces=fb)
    assert m.shape == (len(a),) and m.dtype == np.int64
    map_file = tmp_path / "map.txt"
    subprocess.run([CLI, "match", str(DEMO / "A.ply"), str(DEMO / "B.ply"), "-o", str(map_file)], check=True, capture_output=True)
    np.testing.assert_array_equal(m, np.loadtxt(map_file, dtype=np.int64))
    zoomed = registrar.match(a, b, a_faces=fa, b_faces=fb, zoomout=60)
    cli = [CLI, "match", str(DEMO / "A.ply"), str(DEMO / "B.ply"), "-o", str(map_file), "--zoomout", "60"]
    subprocess.run(cli, check=True, capture_output=True)
    np.testing.assert_array_equal(zoomed, np.loadtxt(map_file, dtype=np.int64))
    assert (zoomed != m).any(), "ZoomOut moved no point"
    unfitted = registrar.match(a, b, a_faces=fa, b_faces=fb, zoomout=60, surface_fit=False)
    subprocess.run(cli + ["--no-surface-fit"], check=True, capture_output=True)
    np.testing.assert_array_equal(unfitted, np.loadtxt(map_file, dtype=np.int64))
    with pytest.raises(ValueError, match="b_faces: index"):
        registrar.match(a, b, a_faces=fa, b_faces=np.array([[0, 1, len(b)]]))


def test_surface_fit_equals_the_cli_and_needs_triangles(registrar, tmp_path):
    # A full-resolution procedural pair: meshes (the demo pair is clouds).
    generate = [CLI, "data", "generate", "--generator", "procedural", "--kind", "pairs", "--count", "1", "--points", "0"]
    subprocess.run(generate + ["--out", str(tmp_path / "set")], check=True, capture_output=True)
    pa, pb = tmp_path / "set" / "000" / "A.off", tmp_path / "set" / "000" / "B.off"
    (a, fa), (b, fb) = transmatch.read_shape(str(pa)), transmatch.read_shape(str(pb))
    assert fa is not None and fb is not None
    fitted = registrar.register(a, b, source_faces=fa, target_faces=fb, surface_fit=True)
    out = tmp_path / "fitted.ply"
    subprocess.run([CLI, "register", str(pa), str(pb), "-o", str(out), "--surface-fit"], check=True, capture_output=True)
    np.testing.assert_array_equal(fitted, transmatch.read_shape(str(out))[0])
    assert np.abs(fitted - registrar.register(a, b)).max() > 1e-3, "the fit moved no point"
    with pytest.raises(ValueError, match="target_faces is missing"):
        registrar.register(a, b, source_faces=fa, surface_fit=True)


def test_any_float_layout_gives_the_same_result(demo, registrar):
    a, b = demo
    plain = registrar.register(a, b)
    np.testing.assert_array_equal(plain, registrar.register(np.asfortranarray(a.astype(np.float64)), b))
    assert registrar.latents(b).shape == (32, 64)


@pytest.mark.parametrize(
    "bad, needle",
    [
        (np.zeros((10, 2), np.float32), "shape [n, 3]"),
        (np.zeros((10, 3), np.int32), "float32 or float64"),
        ([[0.0, 0.0, 0.0]], "numpy array"),
        (np.full((200, 3), np.nan, np.float32), "source"),
    ],
)
def test_bad_arrays_raise_value_errors_naming_the_argument(demo, registrar, bad, needle):
    _, b = demo
    with pytest.raises(ValueError) as e:
        registrar.register(bad, b)
    assert "source" in str(e.value) and needle in str(e.value)


def test_bad_files_and_options_raise_with_the_cli_sentences(tmp_path):
    broken = tmp_path / "broken.ply"
    broken.write_text("ply\nformat ascii 1.0\nelement vertex 3\n")
    with pytest.raises(ValueError, match="broken.ply"):
        transmatch.read_shape(str(broken))
    with pytest.raises(ValueError, match="decoding"):
        transmatch.Registrar(decoding="fast")
    with pytest.raises(OSError, match="nothing.safetensors"):
        transmatch.Registrar(model=str(tmp_path / "nothing.safetensors"))


def test_shapes_round_trip(tmp_path, demo):
    a, _ = demo
    faces = np.array([[0, 1, 2], [1, 2, 3]])
    path = tmp_path / "s.off"
    transmatch.write_shape(str(path), a, faces)
    points, back = transmatch.read_shape(str(path))
    np.testing.assert_array_equal(points, a)
    np.testing.assert_array_equal(back, faces)
    with pytest.raises(ValueError, match="outside"):
        transmatch.write_shape(str(tmp_path / "t.off"), a, np.array([[0, 1, 5000]]))


def test_shapes_in_map_coordinates_keep_their_precision(tmp_path, demo, registrar):
    a, b = demo
    offset = np.array([1.0e7, 250.0, 5.0e6])
    far_a, far_b = a.astype(np.float64) + offset, b.astype(np.float64) + offset
    path = tmp_path / "far.ply"
    transmatch.write_shape(str(path), far_b)
    points, _ = transmatch.read_shape(str(path))
    assert points.dtype == np.float64
    np.testing.assert_allclose(points, far_b, rtol=0, atol=1e-6)
    near = registrar.register(a, b)
    far = registrar.register(far_a, far_b)
    assert near.dtype == np.float32 and far.dtype == np.float64
    np.testing.assert_allclose(far - offset, near, rtol=0, atol=1e-4)


def test_two_registrars_in_two_threads(demo):
    a, b = demo
    want = transmatch.Registrar().register(a, b)
    results = {}

    def work(k):
        results[k] = transmatch.Registrar().register(a, b)

    threads = [threading.Thread(target=work, args=(k,)) for k in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for k in range(2):
        np.testing.assert_array_equal(results[k], want)


def test_evaluate_a_generated_set(tmp_path):
    subprocess.run(
        [CLI, "data", "generate", "--generator", "procedural", "--kind", "pairs", "--count", "2", "--points", "150", "--out", str(tmp_path / "set")],
        check=True,
        capture_output=True,
    )
    agg = transmatch.evaluate(str(tmp_path / "set"))
    assert agg["pairs"] == 2 and 0.0 < agg["mean_geodesic_error"] < 1.0


def test_a_turned_scan_is_matched_as_well_as_a_facing_one(demo, registrar):
    a, b = demo
    gt = np.loadtxt(DEMO / "gt_matching_A_to_B.txt", dtype=np.int64)
    turn = np.array([[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]], dtype=np.float32)  # 180° about y
    turned = b @ turn.T

    def error(m):
        return float(np.linalg.norm(b[m] - b[gt], axis=1).mean())

    facing = error(registrar.match(a, b))
    searched = error(registrar.match(a, turned))
    as_given = error(transmatch.Registrar(orient="as-given").match(a, turned))
    assert searched < 1.15 * facing + 0.002, (searched, facing)
    assert as_given > 2 * searched, (as_given, searched)
    with pytest.raises(ValueError, match="orient"):
        transmatch.Registrar(orient="sideways")
    with pytest.raises(ValueError, match="up"):
        transmatch.Registrar(up="w")
    assert transmatch.Registrar(up="auto").match(a, turned).shape == (len(a),)


def test_a_search_model_of_its_own(demo, registrar):
    a, b = demo
    turn = np.array([[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]], dtype=np.float32)
    turned = b @ turn.T
    # The shipped model as its own search model: the same maps as without one.
    same = transmatch.Registrar(search_model=str(ROOT / "models" / "paper.safetensors"))
    np.testing.assert_array_equal(same.match(a, turned), registrar.match(a, turned))
    with pytest.raises(ValueError, match="search model"):
        transmatch.Registrar(search_model=str(ROOT / "no-such.safetensors"))
