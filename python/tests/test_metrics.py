"""pathguide.relmse / compare / read_exr / write_exr against independent numpy computations."""

import json
import subprocess

import numpy as np
import pytest

import pathguide
from conftest import cli_binary

COMPARE_KEYS = {"test", "reference", "relmse", "relmse_trimmed", "relmse_corrected", "relmse_trimmed_corrected",
                "reference_halves", "relmse_definition", "mse", "mape", "mean_ratio", "mean_test", "mean_reference",
                "nonfinite_values"}


def images(seed=0, shape=(20, 30, 3)):
    rng = np.random.default_rng(seed)
    ref = rng.uniform(0.0, 2.0, shape)
    test = ref + rng.normal(0.0, 0.3, shape)
    return test, ref


def errors(test, ref):
    # The renderer computes on float32 pixels in float64 arithmetic.
    i = np.asarray(test, np.float32).astype(np.float64)
    r = np.asarray(ref, np.float32).astype(np.float64)
    return (i - r) ** 2 / (r ** 2 + 0.01)


def test_relmse_is_the_mean_relative_squared_error():
    test, ref = images()
    expect = errors(test, ref).mean()
    assert pathguide.relmse(test, ref) == pytest.approx(expect, rel=1e-12)
    assert pathguide.relmse(test.astype(np.float32), ref.astype(np.float32)) == pytest.approx(expect, rel=1e-12)
    assert pathguide.relmse(ref, ref) == 0.0


def test_trimmed_relmse_drops_the_largest_tenth_of_a_percent():
    test, ref = images(1, (40, 50, 3))  # 6000 values: the largest 6 are dropped
    test[3, 4, 1] += 1e4
    e = np.sort(errors(test, ref).ravel())
    expect = e[: e.size - 6].mean()
    assert pathguide.relmse(test, ref, trimmed=True) == pytest.approx(expect, rel=1e-12)
    assert pathguide.relmse(test, ref) > 100 * expect


def test_compare_keys_and_values():
    test, ref = images(2)
    c = pathguide.compare(test, ref)
    assert set(c) == COMPARE_KEYS
    assert c["test"] is None and c["reference"] is None
    i = test.astype(np.float32).astype(np.float64)
    r = ref.astype(np.float32).astype(np.float64)
    assert c["relmse"] == pytest.approx(errors(test, ref).mean(), rel=1e-12)
    assert c["mse"] == pytest.approx(((i - r) ** 2).mean(), rel=1e-12)
    assert c["mape"] == pytest.approx((np.abs(i - r) / (np.abs(r) + 0.01)).mean(), rel=1e-12)
    np.testing.assert_allclose(c["mean_ratio"], i.mean(axis=(0, 1)) / r.mean(axis=(0, 1)), rtol=1e-9)
    assert c["nonfinite_values"] == 0


def test_compare_keys_equal_the_clis(tmp_path):
    binary = cli_binary()
    if binary is None:
        pytest.skip("no pathguide binary (set PATHGUIDE_BIN)")
    test, ref = images(3)
    pathguide.write_exr(tmp_path / "t.exr", test)
    pathguide.write_exr(tmp_path / "r.exr", ref)
    out = subprocess.run([binary, "compare", str(tmp_path / "t.exr"), str(tmp_path / "r.exr"), "--json"],
                         check=True, capture_output=True, text=True).stdout
    cli = json.loads(out)
    py = pathguide.compare(str(tmp_path / "t.exr"), str(tmp_path / "r.exr"))
    assert set(cli) == set(py) == COMPARE_KEYS
    for key in COMPARE_KEYS:
        assert cli[key] == py[key], key
    assert py["relmse_corrected"] is None and py["reference_halves"] is None

    # With halves, given to both.
    _, _, a, b = measurement(3, (20, 30, 3))
    pathguide.write_exr(tmp_path / "a.exr", a)
    pathguide.write_exr(tmp_path / "b.exr", b)
    halves = (str(tmp_path / "a.exr"), str(tmp_path / "b.exr"))
    out = subprocess.run([binary, "compare", str(tmp_path / "t.exr"), str(tmp_path / "r.exr"), "--halves", *halves,
                          "--json"], check=True, capture_output=True, text=True).stdout
    cli = json.loads(out)
    py = pathguide.compare(str(tmp_path / "t.exr"), str(tmp_path / "r.exr"), halves=halves)
    assert set(cli) == set(py) == COMPARE_KEYS
    for key in COMPARE_KEYS:
        assert cli[key] == py[key], key
    assert py["reference_halves"] == list(halves)


def measurement(seed, shape, sigma_i=0.3, sigma_r=0.1):
    """A true image T, halves A and B = T + independent N(0, 2 sigma_r^2), R = (A+B)/2, and a test
    image I = T + N(0, sigma_i^2); returned as float32 (I, R, A, B)."""
    rng = np.random.default_rng(seed)
    t = rng.uniform(1.0, 3.0, shape)
    a = (t + rng.normal(0.0, np.sqrt(2) * sigma_r, shape)).astype(np.float32)
    b = (t + rng.normal(0.0, np.sqrt(2) * sigma_r, shape)).astype(np.float32)
    r = ((a.astype(np.float64) + b) / 2).astype(np.float32)
    i = (t + rng.normal(0.0, sigma_i, shape)).astype(np.float32)
    return i, r, a, b


def corrected_errors(test, ref, a, b):
    i, r, a, b = (np.asarray(x, np.float32).astype(np.float64) for x in (test, ref, a, b))
    return ((i - r) ** 2 - (a - b) ** 2 / 4) / (r ** 2 + 0.01)


def test_noise_corrected_relmse_against_numpy():
    test, ref, a, b = measurement(5, (40, 50, 3))  # 6000 values: 6 dropped by the trimmed means
    test[7, 8, 2] += 1e3  # an outlier of the render, dropped by the trimmed means
    plain = errors(test, ref).ravel()
    corr = corrected_errors(test, ref, a, b).ravel()
    assert pathguide.relmse(test, ref, halves=(a, b)) == pytest.approx(corr.mean(), rel=1e-12)
    # Trimmed: the largest 0.1 % of the plain errors dropped, the corrected ones averaged over the rest.
    kept = np.argsort(-plain, kind="stable")[6:]
    assert pathguide.relmse(test, ref, trimmed=True, halves=(a, b)) == pytest.approx(corr[kept].mean(), rel=1e-12)
    assert pathguide.relmse(test, ref, trimmed=True) == pytest.approx(plain[kept].mean(), rel=1e-12)
    c = pathguide.compare(test, ref, halves=(a, b))
    assert c["relmse_corrected"] == pytest.approx(corr.mean(), rel=1e-12)
    assert c["relmse_trimmed_corrected"] == pytest.approx(corr[kept].mean(), rel=1e-12)
    assert c["reference_halves"] == [None, None]
    # Identical halves: no noise, the plain values exactly.
    assert pathguide.relmse(test, ref, halves=(a, a)) == pathguide.relmse(test, ref)
    assert pathguide.relmse(test, ref, trimmed=True, halves=(a, a)) == pathguide.relmse(test, ref, trimmed=True)


def test_noise_corrected_relmse_removes_the_references_part():
    # sigma_r is a third of sigma_i: the plain relMSE carries about 1/9 more, many standard errors.
    # (Values of 1 to 3 keep the denominator's own noise, R instead of T, negligible.)
    test, ref, a, b = measurement(6, (150, 150, 3), sigma_i=0.15, sigma_r=0.05)
    r = ref.astype(np.float64)
    target = (0.15 ** 2 / (r ** 2 + 0.01)).mean()
    reference_part = (0.05 ** 2 / (r ** 2 + 0.01)).mean()
    corr = corrected_errors(test, ref, a, b).ravel()
    se = corr.std(ddof=1) / np.sqrt(corr.size)
    plain_se = errors(test, ref).std(ddof=1) / np.sqrt(corr.size)
    assert reference_part > 10 * plain_se
    corrected = pathguide.relmse(test, ref, halves=(a, b))
    assert abs(corrected - target) < 4 * se
    assert abs(pathguide.relmse(test, ref) - target - reference_part) < 4 * plain_se


def test_halves_from_files_and_bad_halves(tmp_path):
    test, ref, a, b = measurement(7, (12, 16, 3))
    pathguide.write_exr(tmp_path / "a.exr", a)
    pathguide.write_exr(tmp_path / "b.exr", b)
    from_files = pathguide.relmse(test, ref, halves=(tmp_path / "a.exr", str(tmp_path / "b.exr")))
    assert from_files == pathguide.relmse(test, ref, halves=(a, b))
    assert pathguide.compare(test, ref, halves=[str(tmp_path / "a.exr"), b])["reference_halves"] == \
        [str(tmp_path / "a.exr"), None]
    with pytest.raises(ValueError, match=r"halves\[1\] and reference differ in shape: \(12, 15, 3\) vs \(12, 16, 3\)"):
        pathguide.relmse(test, ref, halves=(a, b[:, :15]))
    pathguide.write_exr(tmp_path / "small.exr", b[:, :15])
    with pytest.raises(ValueError, match="small.exr"):
        pathguide.compare(test, ref, halves=(a, tmp_path / "small.exr"))
    with pytest.raises(pathguide.PathguideError, match="nothere.exr"):
        pathguide.relmse(test, ref, halves=(a, tmp_path / "nothere.exr"))
    for bad in [(a,), (a, b, b), "ab", a]:
        with pytest.raises(ValueError, match="pair"):
            pathguide.relmse(test, ref, halves=bad)


def test_shape_mismatch_is_a_value_error():
    test, ref = images()
    with pytest.raises(ValueError, match=r"differ in shape: \(20, 30, 3\) vs \(20, 29, 3\)"):
        pathguide.relmse(test, ref[:, :29])
    with pytest.raises(ValueError, match=r"shape \(height, width, 3\)"):
        pathguide.compare(test[..., :2], ref[..., :2])
    with pytest.raises(ValueError, match="shape"):
        pathguide.relmse(test[0], ref[0])


def test_exr_round_trip(tmp_path):
    test, _ = images(4)
    path = tmp_path / "img.exr"
    pathguide.write_exr(path, test)
    back = pathguide.read_exr(path)
    assert back.dtype == np.float32 and back.shape == test.shape
    np.testing.assert_array_equal(back, test.astype(np.float32))
    with pytest.raises(pathguide.PathguideError, match="nothere.exr"):
        pathguide.read_exr(tmp_path / "nothere.exr")
