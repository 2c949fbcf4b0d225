"""pathguide.relmse / compare / read_exr / write_exr against independent numpy computations."""

import json
import subprocess

import numpy as np
import pytest

import pathguide
from conftest import cli_binary

COMPARE_KEYS = {"test", "reference", "relmse", "relmse_trimmed", "relmse_definition", "mse", "mape",
                "mean_ratio", "mean_test", "mean_reference", "nonfinite_values"}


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
