"""pathguide.render and pathguide.Scene: shapes, statistics, determinism, options and errors."""

import json
import subprocess

import numpy as np
import pytest

import pathguide
from conftest import CBOX, cli_binary


def test_render_returns_finite_float32_images(cbox):
    r = pathguide.render(cbox, integrator="path", spp=4, seed=1)
    for a in (r.image, r.variance):
        assert a.shape == (32, 32, 3)
        assert a.dtype == np.float32
        assert a.flags["C_CONTIGUOUS"]
        assert np.isfinite(a).all()
    assert r.spp == 4
    assert r.image.mean() > 0.0
    assert (r.variance >= 0.0).all()


def test_scene_properties(cbox):
    assert (cbox.width, cbox.height) == (32, 32)
    assert cbox.path == str(CBOX)
    assert cbox.spp == 64
    assert cbox.integrator == "path"
    full = pathguide.Scene(CBOX, defines={"resx": 40, "resy": 20})
    assert (full.width, full.height) == (40, 20)


def test_default_sample_count_is_the_scenes():
    scene = pathguide.Scene(CBOX, defines={"spp": 3}, resolution=(16, 16))
    assert pathguide.render(scene, integrator="path").spp == 3
    # A path instead of a Scene.
    r = pathguide.render(str(CBOX), integrator="path", spp=1)
    assert r.image.shape == (256, 256, 3)


def test_stats_keys_and_values(cbox):
    r = pathguide.render(cbox, integrator="path", spp=4, seed=2, threads=2)
    s = r.stats
    assert list(s) == list(pathguide.STATS_KEYS)
    assert s["integrator"] == "path"
    assert s["scene"] == str(CBOX)
    assert s["output"] is None
    assert (s["width"], s["height"], s["spp"], s["seed"], s["threads"]) == (32, 32, 4, 2, 2)
    assert s["seconds_total"] == pytest.approx(s["seconds_training"] + s["seconds_rendering"])
    assert s["seconds_wall"] >= s["seconds_total"]
    np.testing.assert_allclose(s["image_mean"], r.image.astype(np.float64).mean(axis=(0, 1)), rtol=1e-6)
    assert s["passes"][-1]["spp"] == 4
    assert s["version"] == pathguide.__version__


def test_stats_equal_the_clis(cbox, tmp_path):
    binary = cli_binary()
    if binary is None:
        pytest.skip("no pathguide binary (set PATHGUIDE_BIN)")
    stats = tmp_path / "stats.json"
    subprocess.run(
        [binary, "render", str(CBOX), "--integrator", "path", "--spp", "4", "--seed", "2", "--threads", "2",
         "--resolution", "32x32", "--quiet", "-o", str(tmp_path / "img.exr"), "--stats", str(stats)],
        check=True,
    )
    cli = json.loads(stats.read_text())
    py = pathguide.render(cbox, integrator="path", spp=4, seed=2, threads=2).stats
    assert set(cli) == set(py)
    for key in ("integrator", "scene", "width", "height", "spp", "seed", "threads", "cache_records",
                "training_passes", "nonfinite_samples", "guiding_memory_bytes", "version"):
        assert cli[key] == py[key], key
    # The same image: the same mean (JSON keeps every digit).
    assert cli["image_mean"] == py["image_mean"]
    assert [p["spp"] for p in cli["passes"]] == [p["spp"] for p in py["passes"]]
    # The image the CLI wrote is the array.
    np.testing.assert_array_equal(pathguide.read_exr(tmp_path / "img.exr"),
                                  pathguide.render(cbox, integrator="path", spp=4, seed=2).image)


def test_same_seed_same_image_at_any_thread_count(cbox):
    a = pathguide.render(cbox, integrator="path", spp=4, seed=7, threads=1).image
    b = pathguide.render(cbox, integrator="path", spp=4, seed=7, threads=2).image
    c = pathguide.render(cbox, integrator="path", spp=4, seed=8, threads=2).image
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_options_reach_the_integrator(cbox):
    direct = pathguide.render(cbox, integrator="path", spp=4, max_depth=2).image
    full = pathguide.render(cbox, integrator="path", spp=4, max_depth=-1).image
    # Indirect light only adds.
    assert full.mean() > direct.mean()
    hidden = pathguide.render(cbox, integrator="path", spp=4, max_depth=2, hide_emitters=True).image
    assert hidden.max() < direct.max()
    with pytest.raises(pathguide.PathguideError, match="no_such_parameter"):
        pathguide.render(cbox, integrator="path", spp=1, no_such_parameter=1.5)
    with pytest.raises(TypeError):
        pathguide.render(cbox, integrator="path", spp=1, max_depth=[1])


def as_value(text):
    """A default as the registry writes it, as a Python keyword value."""
    if text in ("true", "false"):
        return text == "true"
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def test_integrators_come_from_the_registry(cbox):
    entries = pathguide.integrators()
    assert tuple(e["name"] for e in entries) == pathguide.INTEGRATORS
    by_name = {e["name"]: e for e in entries}
    assert not by_name["path"]["learns"] and by_name["product"]["cache"]
    assert by_name["ppg"]["learns"] and not by_name["ppg"]["cache"]
    # Every listed option with a value for its default is accepted as a keyword at that value.
    for name in ("path", "vorba"):
        options = {o["name"]: as_value(o["default"]) for o in by_name[name]["options"] if " " not in o["default"]}
        if name == "vorba":  # a small training, the rest at the listed defaults
            options.update(passes=1, photons=1000, importons=1000)
        image = pathguide.render(cbox, integrator=name, spp=1, **options).image
        assert image.shape[2] == 3


def test_errors_are_pathguide_errors(tmp_path):
    assert issubclass(pathguide.PathguideError, RuntimeError)
    missing = tmp_path / "missing.xml"
    with pytest.raises(pathguide.PathguideError, match="missing.xml"):
        pathguide.Scene(missing)
    bad = tmp_path / "bad.xml"
    bad.write_text('<scene version="3.0.0">\n  <shape type="nonsense"/>\n</scene>\n')
    with pytest.raises(pathguide.PathguideError, match=r"bad\.xml:2"):
        pathguide.Scene(bad)
    scene = pathguide.Scene(CBOX, resolution=(8, 8))
    with pytest.raises(pathguide.PathguideError, match="unknown integrator 'bogus'"):
        pathguide.render(scene, integrator="bogus", spp=1)
    with pytest.raises(pathguide.PathguideError, match="--spp must be between 1"):
        pathguide.render(scene, integrator="path", spp=0)
    with pytest.raises(pathguide.PathguideError, match="--time must be a positive"):
        pathguide.render(scene, integrator="path", time=-1.0)
    with pytest.raises(pathguide.PathguideError, match="--threads"):
        pathguide.render(scene, integrator="path", spp=1, threads=0)
    with pytest.raises(ValueError, match="exclude each other"):
        pathguide.render(scene, integrator="path", spp=1, time=1.0)
    with pytest.raises(pathguide.PathguideError, match="need an integrator with a guiding cache"):
        pathguide.render(scene, integrator="path", spp=1, save_guiding=tmp_path / "x.pgc")
    with pytest.raises(ValueError, match="resolution"):
        pathguide.Scene(CBOX, resolution=(0, 8))


def test_time_budget(cbox):
    r = pathguide.render(cbox, integrator="path", time=0.3)
    assert r.spp >= 1
    assert 0.2 < r.stats["seconds_total"] < 2.0
