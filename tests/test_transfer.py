import gc

import numpy as np
import pytest
import warp as wp

from airmesh_warp.transfer import Packed, new_array, upload, upload_rows


def test_upload_writes_in_place_with_the_destinations_dtype(device):
    """upload rewrites the array itself (what captured graphs point at), casting as numpy does."""
    dst = wp.zeros(4, dtype=wp.vec3i, device=device)
    ptr = dst.ptr
    for k in range(3):  # again and again through the same staging buffer on a GPU
        host = np.arange(12, dtype=np.int64).reshape(4, 3) * (k + 1)
        upload(dst, host)
        np.testing.assert_array_equal(dst.numpy(), host)
    assert dst.ptr == ptr
    rest = wp.zeros(3, dtype=wp.float32, device=device)
    values = np.array([0.1, 1.0 / 3.0, 2.5e-8])
    upload(rest, values)
    np.testing.assert_array_equal(rest.numpy(), values.astype(np.float32))


def test_upload_rows_writes_the_leading_rows_only(device):
    """upload_rows fills a frame's substeps of the transforms array (sized for more) and leaves the rest."""
    mirror = np.full((5, 3, 7), -1.0, np.float32)
    dst = wp.array(mirror, dtype=wp.transform, device=device)
    ptr = dst.ptr
    for rows in (2, 5, 1):
        host = np.arange(rows * 21, dtype=np.float32).reshape(rows, 3, 7) + 100 * rows
        upload_rows(dst, host, rows)
        mirror[:rows] = host
        np.testing.assert_array_equal(dst.numpy(), mirror)
    assert dst.ptr == ptr


@wp.kernel
def _take_first(src: wp.array[wp.int32], k: int, out: wp.array[wp.int32]):
    out[k] = src[0]


def test_uploads_in_stream_order_keep_each_value(device):
    """Each upload is read by the launch after it, though the host rewrites the staging array for the next one
    before the device got there (on a GPU the copies are queued, not waited for)."""
    dst = wp.zeros(1, dtype=wp.int32, device=device)
    out = wp.zeros(32, dtype=wp.int32, device=device)
    for k in range(32):
        upload(dst, np.array([k + 100]))
        wp.launch(_take_first, dim=1, inputs=[dst, k, out], device=device)
    np.testing.assert_array_equal(out.numpy(), np.arange(32) + 100)


def test_new_array_holds_what_wp_array_makes(device):
    """new_array is wp.array(host, dtype, device): the same dtype, shape and bytes, and a copy of host."""
    rng = np.random.default_rng(0)
    cases = [(rng.normal(size=7), wp.float32), (rng.integers(-5, 9, size=(6, 3)), wp.vec3i), (rng.normal(size=(5, 3)), wp.vec3),
             (np.arange(4, dtype=np.int32), wp.int32), (np.zeros((0, 2), np.int32), wp.vec2i)]
    for host, dtype in cases:
        made, reference = new_array(host, dtype, device), wp.array(host, dtype=dtype, device=device)
        assert made.dtype == reference.dtype and made.shape == reference.shape
        assert made.numpy().tobytes() == reference.numpy().tobytes()
    host = np.arange(3, dtype=np.float32)
    made = new_array(host, wp.float32, device)
    host[0] = 9.0
    assert made.numpy()[0] == 0.0
    made = new_array(np.arange(5, dtype=np.int64), wp.int32, device)  # the array holds its memory (on the CPU a numpy copy)
    gc.collect()
    copied = wp.zeros(5, dtype=wp.int32, device=device)
    wp.copy(copied, made)
    assert made.numpy().tolist() == copied.numpy().tolist() == [0, 1, 2, 3, 4]


@pytest.mark.parametrize("staged", [None, True])
def test_packed_parts_are_views_of_one_buffer_written_at_once(device, staged):
    """Packed: each part holds what was written (cast as numpy casts), views of one buffer; the same arrays
    while the counts stay, new views where a count changed, a new buffer (generation) where one outgrew its room.
    ``staged`` on the CPU: the GPU's way, through a host staging array and one copy."""
    parts = {"tets": wp.vec4i, "rest": wp.float32, "order": wp.int32}
    packed = Packed(parts, {"tets": 3, "rest": 3, "order": 3}, device, staged=staged)
    rng = np.random.default_rng(1)

    def values(k):
        return {"tets": rng.integers(0, 99, size=(k, 4)), "rest": rng.normal(size=k), "order": rng.permutation(k)}

    for k, grows in ((3, False), (3, False), (2, False), (5, True)):
        before, generation = dict(packed.views), packed.generation
        v = values(k)
        packed.write(v)
        assert (packed.generation != generation) == grows
        for name, dtype in parts.items():
            view = packed.views[name]
            assert view.dtype == dtype and view.shape[0] == k
            expect = np.asarray(v[name]).astype(wp.dtype_to_numpy(getattr(dtype, "_wp_scalar_type_", dtype)))
            np.testing.assert_array_equal(view.numpy(), expect)
            np.testing.assert_array_equal(packed.host(name), expect)
            assert packed.buffer.ptr <= view.ptr < packed.buffer.ptr + 4 * packed.buffer.shape[0]
            assert (view is before.get(name)) == (name in before and before[name].shape[0] == k and not grows)


@pytest.mark.parametrize("staged", [None, True])
def test_packed_writes_in_stream_order_keep_each_value(device, staged):
    """As upload's: each write is read by the launch after it, though the next write rewrites the host side."""
    packed = Packed({"a": wp.int32}, {"a": 1}, device, staged=staged)
    out = wp.zeros(32, dtype=wp.int32, device=device)
    for k in range(32):
        packed.write({"a": np.array([k + 100])})
        wp.launch(_take_first, dim=1, inputs=[packed.views["a"], k, out], device=device)
    np.testing.assert_array_equal(out.numpy(), np.arange(32) + 100)


@wp.kernel
def _add_one(a: wp.array2d[wp.int32]):
    i, j = wp.tid()
    a[i, j] = a[i, j] + 1


@pytest.mark.parametrize("staged", [None, True])
def test_packed_parts_put_apart_whole_views_and_growth_keep_the_devices_rows(device, staged):
    """Packed with ``whole`` views (every row of a part's room: the same arrays from write to write) and rows of
    several elements (``tails``): parts put apart go up with the next write, in one copy; a part outgrowing its
    room moves the buffer and the other parts' rows come along as the device has them (a kernel's writes too)."""
    packed = Packed({"ids": wp.int32, "rows": wp.int32}, {"ids": 4, "rows": 4}, device, staged=staged, tails={"rows": (3,)}, whole=True)
    views = dict(packed.views)
    assert views["ids"].shape == (4,) and views["rows"].shape == (4, 3)
    rows = np.arange(9).reshape(3, 3)
    packed.put({"rows": rows})
    packed.write({"ids": np.array([7, 8])})
    assert packed.views["ids"] is views["ids"] and packed.views["rows"] is views["rows"]
    np.testing.assert_array_equal(packed.views["rows"].numpy()[:3], rows)
    np.testing.assert_array_equal(packed.views["ids"].numpy()[:2], [7, 8])
    np.testing.assert_array_equal(packed.host("rows"), rows)
    wp.launch(_add_one, dim=(3, 3), inputs=[packed.views["rows"]], device=device)  # the device's rows now differ from the host's
    packed.write({"ids": np.arange(10)})  # grows
    assert packed.generation == 2 and packed.views["rows"] is not views["rows"] and packed.views["ids"].shape == (28,)
    np.testing.assert_array_equal(packed.views["rows"].numpy()[:3], rows + 1)
    np.testing.assert_array_equal(packed.views["ids"].numpy()[:10], np.arange(10))
    packed.put({"rows": rows * 2})  # put, then moved by another part's growth before the write: still goes up
    packed.write({"ids": np.arange(40)})
    assert packed.generation == 3
    np.testing.assert_array_equal(packed.views["rows"].numpy()[:3], rows * 2)
    np.testing.assert_array_equal(packed.views["ids"].numpy()[:40], np.arange(40))


def test_recorded_launches_replay_only_the_same_arguments(device):
    """A launch replays while its arrays are the same objects and its dim the same; other arrays or another dim
    record it anew (what each launch writes: that of a plain wp.launch)."""
    from airmesh_warp.kept_buffers import RecordedLaunches, _same
    from airmesh_warp.kernels import metrics as mk

    launches = RecordedLaunches(wp.get_device(device))
    fm, im = wp.zeros(9, dtype=wp.float32, device=device), wp.full(9, 7, dtype=wp.int32, device=device)
    launches.launch(mk.reset_metrics, 3, [], [fm, im])
    reset_fm, reset_im = fm.numpy().copy(), im.numpy().copy()
    assert not np.array_equal(reset_im, np.full(9, 7))
    fm.zero_()
    im.fill_(7)
    launches.launch(mk.reset_metrics, 3, [], [fm, im])  # replayed: the same writes
    assert np.array_equal(fm.numpy(), reset_fm) and np.array_equal(im.numpy(), reset_im)
    other_fm, other_im = wp.zeros(9, dtype=wp.float32, device=device), wp.full(9, 7, dtype=wp.int32, device=device)
    fm.zero_()
    launches.launch(mk.reset_metrics, 2, [], [other_fm, other_im])  # other arrays, another dim: recorded anew
    assert np.array_equal(fm.numpy(), np.zeros(9)) and np.array_equal(other_fm.numpy()[:6], reset_fm[:6])
    assert np.array_equal(other_fm.numpy()[6:], np.zeros(3)) and np.array_equal(other_im.numpy()[6:], np.full(3, 7))
    assert _same(2, 2) and not _same(2, 2.0) and not _same(True, 1) and not _same(fm, other_fm) and _same(fm, fm)


def test_kept_buffer_rows_handed_on_survive_the_buffer_growing():
    """put of the view rows() gave copies nothing, unless the buffer was replaced meanwhile: then the rows are
    copied into the new one (the view shows the old buffer)."""
    from airmesh_warp.kept_buffers import KeptBuffers

    kept = KeptBuffers()
    _, rows = kept.rows("a", 4, wp.int32)
    rows[:] = [1, 2, 3, 4]
    assert kept.put("a", rows, wp.int32).numpy()[:4].tolist() == [1, 2, 3, 4]
    kept.buffer("a", 100, wp.int32)
    assert kept.put("a", rows, wp.int32).numpy()[:4].tolist() == [1, 2, 3, 4]
