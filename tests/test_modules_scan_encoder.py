import pytest
import torch

from torchrl_crowd.modules import ScanEncoder


def test_shapes_single_and_stacked():
    enc = ScanEncoder(n_rays=720, pool_bins=80, out_dim=64)
    assert enc(torch.rand(3, 5, 720) * 6).shape == (3, 5, 64)
    stacked = ScanEncoder(n_rays=720, n_stack=3, pool_bins=80, out_dim=32)
    assert stacked(torch.rand(2, 4, 3, 720) * 6).shape == (2, 4, 32)


def test_min_pool_keeps_the_nearest_return_of_each_bin():
    torch.manual_seed(0)
    enc = ScanEncoder(n_rays=720, pool_bins=80)
    far = torch.full((1, 720), 6.0)
    near_a, near_b = far.clone(), far.clone()
    near_a[0, 0] = 1.0  # both returns fall in bin 0 (rays 0..8)
    near_b[0, 8] = 1.0
    assert torch.allclose(enc(near_a), enc(near_b))
    near_c = far.clone()
    near_c[0, 9] = 1.0  # bin 1
    assert not torch.allclose(enc(near_a), enc(near_c))


def test_pooling_cuts_multiply_adds_about_tenfold():
    raw = ScanEncoder(n_rays=720, n_stack=3, pool_bins=None)
    pooled = ScanEncoder(n_rays=720, n_stack=3, pool_bins=80)
    assert raw.multiply_adds() > 9 * pooled.multiply_adds()
    assert 1.5e6 < raw.multiply_adds() < 2.5e6  # the DMCA encoder on raw rays


@pytest.mark.parametrize(
    "kwargs, match",
    [({"n_rays": 0}, "positive"), ({"pool_bins": 1000}, "pool_bins"), ({"channels": (32,)}, "channels"),
     ({"max_range": 0.0}, "max_range"), ({"n_rays": 8, "pool_bins": None}, "too few")],
)
def test_bad_parameters_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ScanEncoder(**kwargs)


def test_wrong_scan_shape_names_the_fix():
    with pytest.raises(ValueError, match="720"):
        ScanEncoder(n_rays=720)(torch.rand(2, 360))
    with pytest.raises(ValueError, match="ScanStack"):
        ScanEncoder(n_rays=720, n_stack=3)(torch.rand(2, 720))


def test_pooled_input_gives_the_same_embedding():
    torch.manual_seed(0)
    enc = ScanEncoder(n_rays=720, n_stack=3, pool_bins=80)
    scan = torch.rand(2, 5, 3, 720) * 6
    pooled = enc.pool(scan)
    assert pooled.shape == (2, 5, 3, 80)
    assert torch.equal(pooled[0, 0, 0, 0], scan[0, 0, 0, :9].min())
    assert torch.allclose(enc(pooled, pooled=True), enc(scan))


def test_a_raw_scan_of_pool_bins_rays_is_not_taken_as_pooled():
    enc = ScanEncoder(n_rays=64, pool_bins=16)
    with pytest.raises(ValueError, match=r"n_rays=64"):
        enc(torch.rand(2, 16))  # a 16-ray scan, not 16 pooled bins
    with pytest.raises(ValueError, match=r"pooled scans \[\.\.\., 16\]"):
        enc(torch.rand(2, 64), pooled=True)
    with pytest.raises(ValueError, match="does not pool"):
        ScanEncoder(n_rays=64, pool_bins=None)(torch.rand(2, 64), pooled=True)


@pytest.mark.parametrize("n_stack", [1, 3])
def test_chunked_pass_equals_one_pass_with_gradients(n_stack):
    torch.manual_seed(0)
    whole = ScanEncoder(n_rays=90, n_stack=n_stack, pool_bins=30, out_dim=16, chunk_rows=None)
    chunked = ScanEncoder(n_rays=90, n_stack=n_stack, pool_bins=30, out_dim=16, chunk_rows=7)
    chunked.load_state_dict(whole.state_dict())
    shape = (5, 9, 90) if n_stack == 1 else (5, 9, n_stack, 90)
    scan = torch.rand(shape) * 6
    a, b = whole(scan), chunked(scan)
    torch.testing.assert_close(a, b)
    a.square().sum().backward()
    b.square().sum().backward()
    for p, q in zip(whole.parameters(), chunked.parameters()):
        torch.testing.assert_close(p.grad, q.grad)


@pytest.mark.parametrize("bad", [0, -3, 2.5, "big", True])
def test_bad_chunk_rows_raise(bad):
    with pytest.raises(ValueError, match="chunk_rows"):
        ScanEncoder(n_rays=90, pool_bins=30, chunk_rows=bad)
