"""Guiding caches (save/load) and the learnt distribution (pdf, sample, records)."""

import numpy as np
import pytest

import pathguide
from conftest import CBOX

# Small training: a few seconds at most on two cores.
TRAIN = {"passes": 3, "photons": 20000, "importons": 20000}


@pytest.fixture(scope="module")
def scene():
    return pathguide.Scene(CBOX, resolution=(32, 32))


@pytest.fixture(scope="module")
def product(scene):
    return pathguide.train(scene, integrator="product", seed=0, **TRAIN)


@pytest.fixture(scope="module")
def ppg(scene):
    # A low spatial threshold splits the S-tree even at 32x32 pixels.
    return pathguide.train(scene, integrator="ppg", spp=16, spatial_threshold=1000)


def uniform_sphere(n, seed):
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def a_record(field, k=0):
    r = field.records()
    order = np.argsort(-r["radius"])  # a large record: well trained
    i = order[k]
    normal = r["normal"][i]
    if not np.any(normal):
        normal = np.array([0.0, 1.0, 0.0], np.float32)
    return r["position"][i], normal


def test_records(product, ppg):
    for field, name in ((product, "product"), (ppg, "ppg")):
        assert field.integrator == name
        r = field.records()
        n = r["radius"].shape[0]
        assert n > 0
        assert r["position"].shape == (n, 3) and r["normal"].shape == (n, 3)
        assert r["position"].dtype == np.float32
        assert (r["radius"] > 0).all()
    norms = np.linalg.norm(product.records()["normal"], axis=1)
    np.testing.assert_allclose(norms, 1.0, atol=1e-4)


def test_saved_cache_renders_the_trained_image(scene, product, tmp_path):
    cache = tmp_path / "render.pgc"
    trained = pathguide.render(scene, integrator="product", spp=4, seed=3, save_guiding=cache, **TRAIN)
    loaded = pathguide.render(scene, integrator="product", spp=4, seed=3, load_guiding=cache)
    np.testing.assert_array_equal(trained.image, loaded.image)
    assert loaded.stats["training_passes"] == 0 and trained.stats["training_passes"] == 3
    # The field `train` learnt is the one the render learnt: its saved cache renders the same.
    saved = tmp_path / "train.pgc"
    product.save(saved)
    again = pathguide.render(scene, integrator="product", spp=4, seed=3, load_guiding=saved)
    np.testing.assert_array_equal(trained.image, again.image)
    # And train(load_guiding=...) reads it back.
    field = pathguide.train(scene, integrator="product", load_guiding=saved)
    np.testing.assert_array_equal(field.records()["position"], product.records()["position"])


@pytest.mark.parametrize("which", ["product", "ppg"])
def test_pdf_integrates_to_the_mass_sample_draws(which, request):
    # ppg's quadtrees cover the sphere: the pdf integrates to 1. The vorba/product mixtures are
    # untruncated Gaussians on the Lambert-disk chart of the hemisphere: draws that land outside
    # the disk fail, and the pdf integrates to the fraction of draws that succeed, which
    # `sample` measures independently (Bernoulli standard error).
    field = request.getfixturevalue(which)
    for k in range(3):
        p, n = a_record(field, k)
        d = uniform_sphere(400000, seed=k)
        f = field.pdf(p, n, d).astype(np.float64)
        assert f.shape == (400000,) and (f >= 0).all()
        # Monte Carlo: 4π mean(f), with its standard error.
        estimate = 4 * np.pi * f.mean()
        stderr = 4 * np.pi * f.std(ddof=1) / np.sqrt(f.size)
        if which == "ppg":
            mass, mass_err = 1.0, 0.0
        else:
            _, pdfs = field.sample(p, n, 200000, seed=10 + k)
            mass = (pdfs > 0).mean()
            mass_err = np.sqrt(mass * (1 - mass) / pdfs.size)
            assert mass > 0.5
        assert abs(estimate - mass) < 4 * np.hypot(stderr, mass_err) + 1e-4, (estimate, stderr, mass)


@pytest.mark.parametrize("which", ["product", "ppg"])
def test_sample_pdfs_equal_pdf(which, request):
    field = request.getfixturevalue(which)
    p, n = a_record(field)
    d, pdfs = field.sample(p, n, 2000, seed=5)
    assert d.shape == (2000, 3) and pdfs.shape == (2000,)
    ok = pdfs > 0
    assert ok.mean() > 0.5
    np.testing.assert_allclose(np.linalg.norm(d[ok], axis=1), 1.0, atol=1e-4)
    np.testing.assert_allclose(field.pdf(p, n, d[ok]), pdfs[ok], rtol=1e-4)
    # Deterministic.
    d2, p2 = field.sample(p, n, 2000, seed=5)
    np.testing.assert_array_equal(d, d2)
    np.testing.assert_array_equal(pdfs, p2)
    d3, _ = field.sample(p, n, 2000, seed=6)
    assert not np.array_equal(d, d3)


def test_samples_follow_the_pdf(product):
    # The mean direction of the samples estimates the integral of d·pdf(d) over the sphere, which
    # a uniform Monte Carlo estimate of the pdf gives independently; both with standard errors.
    p, n = a_record(product)
    d, pdfs = product.sample(p, n, 200000, seed=1)
    # Failed draws (pdf 0: the mass the pdf lacks, see above) count as the zero vector.
    d = np.where((pdfs > 0)[:, None], d, 0.0).astype(np.float64)
    sampled = d.mean(axis=0)
    sampled_err = d.std(axis=0, ddof=1) / np.sqrt(len(d))
    u = uniform_sphere(400000, seed=9)
    g = 4 * np.pi * product.pdf(p, n, u).astype(np.float64)[:, None] * u
    integral = g.mean(axis=0)
    integral_err = g.std(axis=0, ddof=1) / np.sqrt(len(u))
    bound = 5 * np.hypot(sampled_err, integral_err) + 1e-3
    assert (np.abs(sampled - integral) < bound).all(), (sampled, integral, bound)


def test_training_errors(scene, tmp_path):
    with pytest.raises(pathguide.PathguideError, match="learns no guiding"):
        pathguide.train(scene, integrator="path")
    with pytest.raises(pathguide.PathguideError):
        pathguide.train(scene, integrator="product", load_guiding=tmp_path / "none.pgc")
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        pathguide.train(scene, integrator="vorba", passes=2, photons=1000, importons=1000).pdf(
            [0, 0, 0], [0, 1, 0], np.zeros((4, 2)))


def test_inspect_maps_agree_with_pdf(product):
    """inspect()'s learnt lat-long map is the learnt density: its integral over the sphere
    (solid-angle quadrature) equals the fraction of sample() draws that succeed at the vertex's
    record, which is the mixture's mass inside its chart (independent Monte Carlo)."""
    w, h = 256, 128
    ins = product.inspect((5, 29), truth_spp=4, disk_size=24, latlong=(w, h), threads=2)
    assert set(ins["disk"]) >= {"learnt", "bsdf", "product", "sampling", "truth_radiance", "truth_product"}
    disk = ins["disk"]["learnt"]
    assert disk.shape == (24, 24) and disk.dtype == np.float32
    assert np.isnan(disk[0, 0]) and np.isfinite(disk[12, 12])
    assert ins["latlong"]["learnt"].shape == (h, w)
    assert ins["record"] is not None and ins["record"]["radius"] > 0
    for key, value in ins["correlations"].items():
        assert -1.0 <= value <= 1.0 or np.isnan(value), key
    theta = np.linspace(0.0, np.pi, h + 1)
    solid_angle = (2 * np.pi / w) * (np.cos(theta[:-1]) - np.cos(theta[1:]))
    integral = float((ins["latlong"]["learnt"] * solid_angle[:, None]).sum())
    p, n = ins["vertex"]["position"], ins["vertex"]["normal"]
    count = 40000
    _, pdfs = product.sample(p, n, count, seed=5)
    ok = float((pdfs > 0).mean())
    se = np.sqrt(ok * (1 - ok) / count)
    assert abs(integral - ok) < 4 * se + 0.01, (integral, ok)
    # Every map integrates to at most 1 (the truth to exactly 1, where light arrives).
    truth = float((np.nan_to_num(ins["latlong"]["truth_full"]) * solid_angle[:, None]).sum())
    assert abs(truth - 1.0) < 1e-3, truth


def test_guided_learns_while_it_renders(scene, tmp_path):
    # `guided` learns from its camera paths: its render saves the field it learnt, `train` learns
    # the same field (it renders the same iterations), and a render from the saved field learns
    # nothing more.
    cache = tmp_path / "guided.pgc"
    out = pathguide.render(scene, integrator="guided", spp=16, seed=3, save_guiding=cache)
    assert out.stats["training_passes"] >= 3 and out.stats["cache_records"] > 0
    field = pathguide.train(scene, integrator="guided", spp=16, seed=3)
    assert field.integrator == "guided"
    saved = tmp_path / "train.pgc"
    field.save(saved)
    assert saved.read_bytes() == cache.read_bytes()
    loaded = pathguide.render(scene, integrator="guided", spp=8, seed=4, load_guiding=cache)
    assert loaded.stats["training_passes"] == 0
    assert np.isfinite(loaded.image).all()
