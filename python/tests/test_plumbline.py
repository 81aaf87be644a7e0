"""The Python package against the command-line tool: levelled frames equal byte for byte on the CPU
backend for every dtype and shape, detection and calibration equal, and every bad input refused with
the library's message as a Python exception."""

import decimal
import json
import os
import pathlib
import pickle
import threading
import time
import zlib

import numpy as np
import pytest

import plumbline

# A frame with a few vertical bars, for the detection and GIL tests.
BAR_WIDTH = 9


def bars(height, width, seed=0):
    rng = np.random.default_rng(seed)
    img = np.full((height, width), 200, np.uint8)
    for x in range(40, width - 40, 97):
        img[20 : height - 20, x : x + BAR_WIDTH] = 40
    noise = rng.integers(0, 4, size=img.shape, dtype=np.uint8)
    return img + noise


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """A 320x240 division-model camera and a calibration close to System 1's mount."""
    d = tmp_path_factory.mktemp("small")
    cam = plumbline.Camera.from_dict(
        {
            "width": 320,
            "height": 240,
            "fx": 300.0,
            "fy": 300.0,
            "cx": 161.5,
            "cy": 118.25,
            "distortion": {"model": "division", "lambda": -0.08},
        }
    )
    (d / "camera.json").write_text(json.dumps(cam.to_dict()))
    r = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
    a = np.radians(1.5)
    twist = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    cal = plumbline.Calibration.from_matrix(twist @ r)
    (d / "calib.json").write_text(json.dumps({"R_ic": cal.R_ic.tolist()}))
    return d, cam, cal


def random_frame(shape, dtype, seed):
    rng = np.random.default_rng(seed)
    top = 256 if dtype == np.uint8 else 65536
    return rng.integers(0, top, size=shape, dtype=np.uint32).astype(dtype)


SHAPES = [(240, 320), (240, 320, 1), (240, 320, 2), (240, 320, 3), (240, 320, 4)]


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("canvas", ["same", "fit", "crop"])
def test_every_dtype_and_shape_equals_the_cli_byte_for_byte(small, run_cli, tmp_path, dtype, shape, canvas):
    d, cam, cal = small
    frame = random_frame(shape, dtype, seed=len(shape) * 10 + shape[-1])
    src = tmp_path / "in.png"
    plumbline.write_image(src, frame)
    out = tmp_path / "out.png"
    flags = {"same": [], "fit": ["--fit"], "crop": ["--crop"]}[canvas]
    run_cli(
        "correct", "--backend", "cpu", "--camera", d / "camera.json", "--calib", d / "calib.json",
        "--tilt", "3.5,-2.25", "--input", src, "--output", out, *flags,
    )
    expected = plumbline.read_image(out)
    corrector = plumbline.Corrector(cam, cal, backend="cpu", canvas=canvas)
    got = corrector.correct(frame, 3.5, -2.25)
    assert got.dtype == frame.dtype
    # A single channel comes back with the input's own rank; the file reads back as (H, W).
    assert got.ndim == frame.ndim
    assert np.array_equal(got.reshape(expected.shape), expected)
    w, h = corrector.output_size(3.5, -2.25)
    assert got.shape[:2] == (h, w)


def test_real_views_equal_the_cli_and_out_is_reused(scene, run_cli, tmp_path):
    camera, calib, views = scene
    cam, cal = plumbline.Camera.load(camera), plumbline.Calibration.load(calib)
    corrector = plumbline.Corrector(cam, cal, backend="cpu")
    assert corrector.backend == "cpu"
    out = None
    for path, theta, phi in views[:3]:
        target = tmp_path / (path.stem + ".pnm")
        h_file = tmp_path / (path.stem + ".h.json")
        run_cli(
            "correct", "--backend", "cpu", "--camera", camera, "--calib", calib,
            "--tilt", f"{theta},{phi}", "--input", path, "--output", target, "--homography-out", h_file,
        )
        frame = plumbline.read_image(path)
        assert frame.shape[:2] == (cam.height, cam.width)
        first = out is None
        result = corrector.correct(frame, theta, phi, out=out)
        if first:
            out = result
        else:
            assert result is out
        assert np.array_equal(result, plumbline.read_image(target)), path.name
        h = json.loads(h_file.read_text())
        h = np.array(h["H"] if isinstance(h, dict) else h)
        np.testing.assert_allclose(corrector.homography(theta, phi), h, rtol=1e-12, atol=1e-9)


def test_a_read_only_frame_is_read_in_place(small):
    _, cam, cal = small
    frame = random_frame((240, 320, 3), np.uint8, 3)
    frozen = np.frombuffer(frame.tobytes(), np.uint8).reshape(frame.shape)
    assert not frozen.flags.writeable
    corrector = plumbline.Corrector(cam, cal, backend="cpu")
    assert np.array_equal(corrector.correct(frozen, 1.0, 2.0), corrector.correct(frame, 1.0, 2.0))


def test_detection_and_calibration_equal_the_cli(scene, run_cli, tmp_path):
    camera, _, views = scene
    cam = plumbline.Camera.load(camera)
    chosen = views[:6]
    obs = tmp_path / "obs.json"
    readings = tmp_path / "readings.csv"
    readings.write_text("image,theta,phi\n" + "".join(f"{p.name},{t!r},{f!r}\n" for p, t, f in chosen))
    run_cli(
        "detect", "--backend", "cpu", "--camera", camera, "--readings", readings,
        "--output", obs, *[p for p, _, _ in chosen],
    )
    stored = json.loads(obs.read_text())
    images = stored["images"] if isinstance(stored, dict) else stored
    detector = plumbline.Detector(cam, backend="cpu")
    py_views = []
    for (path, theta, phi), image in zip(chosen, images):
        lines = detector.detect(plumbline.read_image(path))
        assert lines.dtype == np.float64 and lines.shape[1] == 4
        assert len(lines) >= 10, path.name
        expected = np.array(image["lines"], dtype=np.float64).reshape(-1, 4)
        assert np.array_equal(lines, expected), path.name
        py_views.append((theta, phi, lines))
    # The one-call function is the same detector.
    first = plumbline.detect(plumbline.read_image(chosen[0][0]), cam, backend="cpu")
    assert np.array_equal(first, py_views[0][2])
    out = tmp_path / "calib.json"
    run_cli("calibrate", "--camera", camera, "--observations", obs, "--output", out)
    cli = plumbline.Calibration.load(out)
    fitted = plumbline.calibrate(cam, py_views)
    np.testing.assert_allclose(fitted.R_ic, cli.R_ic, atol=1e-12)
    np.testing.assert_allclose(fitted.covariance_rad2, cli.covariance_rad2, rtol=1e-9, atol=1e-18)
    assert fitted.lines_used > 0 and fitted.sigma_px > 0
    # With the calibration and a reading, detection votes about the predicted vanishing point.
    guided = detector.detect(plumbline.read_image(chosen[0][0]), calibration=fitted, reading=chosen[0][1:])
    assert len(guided) >= 10
    # The reading as a list or an array (as JSON and numpy give it) is the same reading.
    view = plumbline.read_image(chosen[0][0])
    for given in (list(chosen[0][1:]), np.array(chosen[0][1:])):
        assert np.array_equal(detector.detect(view, calibration=fitted, reading=given), guided)
    bad = error(TypeError, detector.detect, view, calibration=fitted, reading=(1.0, 2.0, 3.0))
    assert bad.startswith("reading:") and "length 3" in bad, bad
    # The observations file `detect` wrote, read from Python: the same views, named, and the same
    # fit; written back, the command-line tool fits the same from it.
    loaded = plumbline.read_observations(obs)
    assert [v[0] for v in loaded] == [p.name for p, _, _ in chosen]
    for (name, theta, phi, lines), (t, f, mine) in zip(loaded, py_views):
        assert (theta, phi) == (t, f) and lines.dtype == np.float64
        assert np.array_equal(lines, mine), name
    from_file = plumbline.calibrate(cam, loaded)
    np.testing.assert_allclose(from_file.R_ic, cli.R_ic, atol=1e-12)
    again = tmp_path / "again.json"
    plumbline.write_observations(again, loaded)
    run_cli("calibrate", "--camera", camera, "--observations", again, "--output", tmp_path / "again_calib.json")
    np.testing.assert_array_equal(plumbline.Calibration.load(tmp_path / "again_calib.json").R_ic, cli.R_ic)
    # A view without a reading, as detect writes it without --readings, is refused by name, and
    # so are views named twice and a name that is not one.
    bare = tmp_path / "bare.json"
    run_cli("detect", "--backend", "cpu", "--camera", camera, "--output", bare, chosen[0][0])
    assert "has no reading" in error(ValueError, plumbline.read_observations, bare)
    twice = [loaded[0], loaded[0]]
    assert "each view appears once" in error(ValueError, plumbline.write_observations, tmp_path / "t.json", twice)
    assert not (tmp_path / "t.json").exists()
    assert "name must be a string" in error(TypeError, plumbline.calibrate, cam, [(1, 1.0, 2.0, loaded[0][3])])
    assert error(OSError, plumbline.read_observations, tmp_path / "missing.json")


def test_the_gil_is_released_while_a_frame_is_levelled(small):
    _, _, cal = small
    cam = plumbline.Camera.from_dict(
        {"width": 2048, "height": 1536, "fx": 1900.0, "fy": 1900.0, "cx": 1023.5, "cy": 767.5}
    )
    corrector = plumbline.Corrector(cam, cal, backend="cpu")
    frame = random_frame((1536, 2048, 3), np.uint8, 5)
    out = corrector.correct(frame, 2.0, 1.0)
    done = threading.Event()
    took = []

    def work():
        t = time.perf_counter()
        for _ in range(5):
            corrector.correct(frame, 2.0, 1.0, out=out)
        took.append(time.perf_counter() - t)
        done.set()

    worker = threading.Thread(target=work)
    worker.start()
    last, widest = time.perf_counter(), 0.0
    while not done.is_set():
        now = time.perf_counter()
        widest = max(widest, now - last)
        last = now
    worker.join()
    per_call = took[0] / 5
    # Held, the GIL would stop this loop for a whole call; released, only for the interpreter's
    # switch interval (5 ms) at a time.
    assert widest < 0.5 * per_call, f"the loop stalled {widest * 1e3:.1f} ms; a call takes {per_call * 1e3:.1f} ms"


def in_threads(work, n):
    """Runs `work` on `n` threads at once and waits for them."""
    workers = [threading.Thread(target=work) for _ in range(n)]
    for w in workers:
        w.start()
    for w in workers:
        w.join()


def test_threads_sharing_one_corrector_take_turns(small):
    """Calls on one object from several threads wait for each other (the GIL released meanwhile)
    instead of failing, and every result is the single-threaded one."""
    _, cam, cal = small
    corrector = plumbline.Corrector(cam, cal, backend="cpu")
    detector = plumbline.Detector(cam, backend="cpu")
    frame = random_frame((240, 320, 3), np.uint8, 9)
    expected = corrector.correct(frame, 2.0, -1.0)
    gray = bars(240, 320)
    lines = detector.detect(gray)
    failures = []

    def work():
        try:
            for _ in range(20):
                if not np.array_equal(corrector.correct(frame, 2.0, -1.0), expected):
                    failures.append("a levelled frame differs")
                corrector.homography(2.0, -1.0)
                if not np.array_equal(detector.detect(gray), lines):
                    failures.append("detected lines differ")
        except Exception as e:  # noqa: BLE001 - any failure is the test's finding
            failures.append(repr(e))

    in_threads(work, 4)
    assert failures == []


def test_an_out_array_another_thread_is_writing_into_is_refused_by_name(small):
    """Calls take turns, but an out array is each call's own: one that another thread's call holds
    is refused as such (it was blamed on sharing memory with the frame), never written twice at
    once; each call that runs gives the single-threaded result."""
    _, cam, cal = small
    corrector = plumbline.Corrector(cam, cal, backend="cpu")
    frame = random_frame((240, 320, 3), np.uint8, 11)
    expected = corrector.correct(frame, 2.0, -1.0)
    out = np.empty_like(expected)
    messages, wrong = [], []

    def work():
        for _ in range(25):
            try:
                mine = corrector.correct(frame, 2.0, -1.0, out=out)
                if mine is not out:
                    wrong.append("out was not returned")
            except ValueError as e:
                messages.append(str(e))

    in_threads(work, 4)
    assert wrong == []
    assert all("another call is writing into this array" in m for m in messages), messages[:2]
    assert not any("shares memory" in m for m in messages)
    assert np.array_equal(corrector.correct(frame, 2.0, -1.0, out=out), expected)


def test_cameras_calibrations_and_engines_pickle_and_save(small, tmp_path, scene):
    _, cam, cal = small
    assert pickle.loads(pickle.dumps(cam)).to_dict() == cam.to_dict()
    back = pickle.loads(pickle.dumps(cal))
    assert np.array_equal(back.R_ic, cal.R_ic)
    corrector = plumbline.Corrector(cam, cal, backend="cpu", canvas="fit")
    frame = random_frame((240, 320), np.uint8, 3)
    reopened = pickle.loads(pickle.dumps(corrector))
    assert reopened.backend == "cpu"
    assert np.array_equal(reopened.correct(frame, 3.0, 1.0), corrector.correct(frame, 3.0, 1.0))
    detector = pickle.loads(pickle.dumps(plumbline.Detector(cam, min_length=40.0, backend="cpu")))
    assert "min_length=40" in repr(detector)
    # Without min_length, the command line's default for the frame size (60 px at 1024 x 768 and
    # up, in proportion below), kept through pickling.
    detector = pickle.loads(pickle.dumps(plumbline.Detector(cam, backend="cpu")))
    assert "Detector(320x240, min_length=18.75," in repr(detector)

    # A fit keeps its figures through save/load and pickling, and its file is calibrate's.
    camera_file, _, views = scene
    camera = plumbline.Camera.load(camera_file)
    detector = plumbline.Detector(camera, backend="cpu")
    assert "min_length=60," in repr(detector)
    fitted = plumbline.calibrate(camera, [(t, p, detector.detect(plumbline.read_image(f))) for f, t, p in views[:8]])
    fitted.save(tmp_path / "calib.json")
    on_disk = json.loads((tmp_path / "calib.json").read_text())
    assert on_disk["lines_used"] == fitted.lines_used and "euler_deg" in on_disk
    loaded, unpickled = plumbline.Calibration.load(tmp_path / "calib.json"), pickle.loads(pickle.dumps(fitted))
    # Read from the file, R_ic is re-orthonormalised (as the command-line tool reads it): the last
    # bits may move. Unpickled, it is exact.
    assert np.abs(loaded.R_ic - fitted.R_ic).max() < 1e-15
    assert np.array_equal(unpickled.R_ic, fitted.R_ic)
    for again in (loaded, unpickled):
        assert np.array_equal(again.covariance_rad2, fitted.covariance_rad2)
        assert (again.sigma_px, again.lines_used) == (fitted.sigma_px, fitted.lines_used)
    camera.save(tmp_path / "camera.json")
    assert plumbline.Camera.load(tmp_path / "camera.json").to_dict() == camera.to_dict()
    # A camera file's other keys (calibrate-camera's residuals and views) were dropped by save,
    # to_dict and pickling; they are kept, the camera's own keys written from its values.
    rich = dict(camera.to_dict(), rms_reprojection_px=0.2, views=["left01.jpg"], method="zhang")
    (tmp_path / "rich.json").write_text(json.dumps(rich))
    kept = plumbline.Camera.load(tmp_path / "rich.json")
    kept.save(tmp_path / "rich.json")
    assert json.loads((tmp_path / "rich.json").read_text()) == rich
    assert pickle.loads(pickle.dumps(kept)).to_dict() == rich
    assert plumbline.Camera.from_dict(rich).to_dict() == rich
    assert "distortion=" in repr(kept) and camera.to_dict()["distortion"]["model"] in repr(kept)
    as_dict = dict(fitted.to_dict(), R_ic=np.array(fitted.R_ic))
    assert np.abs(plumbline.Calibration.from_dict(as_dict).R_ic - fitted.R_ic).max() < 1e-15
    bad = dict(fitted.to_dict(), R_ic=[[1.0, 0.0, 0.0], [0.0, float("nan"), 0.0], [0.0, 0.0, 1.0]])
    assert "R_ic[1][1] must be a finite number" in error(ValueError, plumbline.Calibration.from_dict, bad)


def test_an_out_sharing_the_frames_memory_is_refused(small):
    _, cam, cal = small
    c = plumbline.Corrector(cam, cal, backend="cpu")
    frame = random_frame((241, 320, 3), np.uint8, 4)
    before = frame.copy()
    assert "shares memory with the frame" in error(ValueError, c.correct, frame[:240], 1, 2, out=frame[:240])
    assert "shares memory with the frame" in error(ValueError, c.correct, frame[1:], 1, 2, out=frame[:240])
    assert np.array_equal(frame, before)
    # Two arrays over one buffer: numpy sees no common base, the memory is still one.
    buf = bytearray(before[:240].tobytes())
    a = np.frombuffer(buf, np.uint8).reshape((240, 320, 3))
    b = np.frombuffer(buf, np.uint8).reshape((240, 320, 3))
    assert "shares memory with the frame" in error(ValueError, c.correct, a, 1, 2, out=b)
    assert bytes(buf) == before[:240].tobytes()
    # Disjoint halves of one buffer are two arrays.
    both = bytearray(2 * 240 * 320 * 3)
    both[: 240 * 320 * 3] = before[:240].tobytes()
    src = np.frombuffer(both, np.uint8, count=240 * 320 * 3).reshape((240, 320, 3))
    dst = np.frombuffer(both, np.uint8, offset=240 * 320 * 3).reshape((240, 320, 3))
    assert np.array_equal(c.correct(src, 1, 2, out=dst), c.correct(before[:240], 1, 2))


def test_an_out_mapping_the_frames_file_bytes_again_is_refused(small, tmp_path):
    """One file mapped twice (a read-only memmap and a writable one) or one shared-memory segment
    attached twice is one memory at two addresses: the levelled frame was written over the frame
    it was reading, wrong without a word. Disjoint parts of one file are two frames."""
    from multiprocessing import shared_memory

    _, cam, cal = small
    c = plumbline.Corrector(cam, cal, backend="cpu")
    frame = random_frame((240, 320, 3), np.uint8, 6)
    expected = c.correct(frame, 1, 2)
    path = tmp_path / "frames.raw"
    np.concatenate([frame, frame]).tofile(path)
    src = np.memmap(path, np.uint8, "r", shape=frame.shape)
    dst = np.memmap(path, np.uint8, "r+", shape=frame.shape)
    message = error(ValueError, c.correct, src, 1, 2, out=dst)
    assert "shares memory with the frame" in message and "frames.raw" in message
    assert np.array_equal(np.asarray(src), frame)
    other = np.memmap(path, np.uint8, "r+", offset=frame.nbytes, shape=frame.shape)
    assert np.array_equal(c.correct(src, 1, 2, out=other), expected)
    del src, dst, other

    shm = shared_memory.SharedMemory(create=True, size=frame.nbytes)
    again = shared_memory.SharedMemory(name=shm.name)
    try:
        a = np.ndarray(frame.shape, np.uint8, buffer=shm.buf)
        a[:] = frame
        b = np.ndarray(frame.shape, np.uint8, buffer=again.buf)
        assert "shares memory with the frame" in error(ValueError, c.correct, a, 1, 2, out=b)
        assert np.array_equal(a, frame)
        del a, b
    finally:
        again.close()
        shm.close()
        shm.unlink()


def test_unaligned_16_bit_samples_are_named_with_a_way_out(small):
    _, cam, cal = small
    c = plumbline.Corrector(cam, cal, backend="cpu")
    frame = random_frame((240, 320), np.uint16, 5)
    raw = bytearray(1) + bytearray(frame.tobytes())
    odd = np.frombuffer(raw, np.uint16, offset=1).reshape(frame.shape)
    message = error(ValueError, c.correct, odd, 1, 2)
    assert "not aligned to 2 bytes" in message and ".copy()" in message
    assert np.array_equal(c.correct(odd.copy(), 1, 2), c.correct(frame, 1, 2))
    assert "a numpy scalar (uint8)" in error(ValueError, c.correct, np.uint8(3), 1, 2)


def _level_in_child(args):
    corrector, frame = args
    return corrector.correct(frame, 1.0, 2.0)


def test_a_forked_child_levels_with_what_its_parent_made(small):
    # rayon's global pool does not survive fork(): calls in a forked child run in a pool of the
    # child's own. (Before, the child's first parallel loop waited forever.)
    import multiprocessing

    _, cam, cal = small
    c = plumbline.Corrector(cam, cal, backend="cpu")
    frame = random_frame((240, 320, 3), np.uint8, 6)
    expected = c.correct(frame, 1.0, 2.0)
    with multiprocessing.get_context("fork").Pool(2) as pool:
        results = pool.map_async(_level_in_child, [(c, frame)] * 2).get(timeout=60)
    for r in results:
        assert np.array_equal(r, expected)
    pid = os.fork()
    if pid == 0:
        # The inherited object itself (no pickling) in a bare fork.
        ok = np.array_equal(c.correct(frame, 1.0, 2.0), expected)
        os._exit(0 if ok else 1)
    deadline = time.time() + 60
    while True:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            break
        if time.time() > deadline:
            os.kill(pid, 9)
            pytest.fail("a forked child hung levelling a frame")
        time.sleep(0.05)
    assert os.waitstatus_to_exitcode(status) == 0


def error(kind, fn, *args, **kwargs):
    with pytest.raises(kind) as info:
        fn(*args, **kwargs)
    return str(info.value)


def test_bad_frames_and_outputs_are_refused_by_name(small):
    _, cam, cal = small
    c = plumbline.Corrector(cam, cal, backend="cpu")
    good = random_frame((240, 320, 3), np.uint8, 1)
    assert "uint8 or uint16, not float32" in error(ValueError, c.correct, good.astype(np.float32), 1, 2)
    assert "uint8 or uint16" in error(ValueError, c.correct, [[1, 2], [3, 4]], 1, 2)
    assert "not C-contiguous" in error(ValueError, c.correct, np.asfortranarray(good), 1, 2)
    assert "not C-contiguous" in error(ValueError, c.correct, good[:, ::-1], 1, 2)
    assert "(H, W) or (H, W, C)" in error(ValueError, c.correct, np.zeros((240, 320, 5), np.uint8), 1, 2)
    assert "(H, W) or (H, W, C)" in error(ValueError, c.correct, np.zeros((2, 240, 320, 3), np.uint8), 1, 2)
    assert "is empty (shape (0, 320))" in error(ValueError, c.correct, np.zeros((0, 320), np.uint8), 1, 2)
    assert "astype('=u2')" in error(ValueError, c.correct, good.astype(">u2"), 1, 2)
    # One message for a frame of the wrong size from both engines (the detector said "image:").
    wrong = error(ValueError, c.correct, np.zeros((100, 100), np.uint8), 1, 2)
    assert wrong == "frame: is 100x100 but the camera file describes 320x240 images"
    assert error(ValueError, plumbline.Detector(cam, backend="cpu").detect, np.zeros((100, 100), np.uint8)) == wrong
    assert "outside the sensor's domain" in error(ValueError, c.correct, good, 80.0, 80.0)
    assert "theta" in error(ValueError, c.correct, good, float("nan"), 0.0)
    out = np.zeros((240, 320, 3), np.uint8)
    assert "the levelled frame needs (240, 320, 3)" in error(ValueError, c.correct, good, 1, 2, out=out[:100])
    assert "frame's dtype" in error(ValueError, c.correct, good, 1, 2, out=out.astype(np.uint16))
    assert "not C-contiguous" in error(ValueError, c.correct, good, 1, 2, out=np.zeros((240, 640, 3), np.uint8)[:, ::2])
    message = error(ValueError, c.correct, good, 1, 2, out=np.asfortranarray(out))
    assert "not C-contiguous" in message and "ascontiguousarray" not in message
    frozen = np.frombuffer(out.tobytes(), np.uint8).reshape(out.shape)
    assert "read-only" in error(ValueError, c.correct, good, 1, 2, out=frozen)


def test_bad_settings_files_and_matrices_are_refused(small, tmp_path):
    _, cam, cal = small
    assert "canvas" in error(ValueError, plumbline.Corrector, cam, cal, canvas="wide")
    assert plumbline.Corrector(cam, cal, backend="CPU", canvas="FIT").output_size(1, 2) == plumbline.Corrector(cam, cal, backend="cpu", canvas="fit").output_size(1, 2)
    assert "/" in error(IsADirectoryError, plumbline.Camera.load, tmp_path)
    assert "backend" in error(ValueError, plumbline.Corrector, cam, cal, backend="tpu").lower()
    # Settings are named by the argument that set them, as the tool names its flags.
    assert error(ValueError, plumbline.Detector, cam, min_length=-5).startswith("min_length: ")
    image = tmp_path / "one.png"
    plumbline.write_image(image, np.zeros((4, 4), np.uint8))
    for budget in (0, -1, float("nan"), float("inf")):
        assert error(ValueError, plumbline.read_image, image, max_megapixels=budget).startswith("max_megapixels: ")
        assert error(ValueError, plumbline.Corrector, cam, cal, max_megapixels=budget).startswith("max_megapixels: ")
    # Any budget a number of megapixels can be (an OverflowError naming nothing before).
    assert plumbline.read_image(image, max_megapixels=2**70).shape == (4, 4)
    assert plumbline.read_image(image, max_megapixels=0.5).shape == (4, 4)
    assert "fx" in error(ValueError, plumbline.Camera.from_dict, {"width": 320, "height": 240, "fy": 1.0, "cx": 1.0, "cy": 1.0})
    bad = {"width": 320, "height": 240, "fx": float("nan"), "fy": 300.0, "cx": 160.0, "cy": 120.0}
    assert "fx must be a finite number" in error(ValueError, plumbline.Camera.from_dict, bad)
    bad = dict(bad, fx=300.0, distortion={"model": "division", "lambda": float("inf")})
    assert "distortion.lambda" in error(ValueError, plumbline.Camera.from_dict, bad)
    # A Decimal is a number; a Path, a set or an integer beyond a float's range is named by key.
    good = dict(bad, distortion={"model": "division", "lambda": decimal.Decimal("-0.1")})
    assert plumbline.Camera.from_dict(good).to_dict()["distortion"]["lambda"] == -0.1
    assert "fx must be a number, a string or a list of them, not a PosixPath" in error(ValueError, plumbline.Camera.from_dict, dict(good, fx=pathlib.Path("300")))
    assert "distortion.lambda must be" in error(ValueError, plumbline.Camera.from_dict, dict(good, distortion={"model": "division", "lambda": {1}}))
    assert "cy is 401 digits long" in error(ValueError, plumbline.Camera.from_dict, dict(good, cy=10**400))
    missing = tmp_path / "none.json"
    assert "none.json" in error(OSError, plumbline.Camera.load, missing)
    broken = tmp_path / "broken.json"
    broken.write_text('{"width": 320,')
    assert "broken.json" in error(ValueError, plumbline.Camera.load, broken)
    assert "broken.json" in error(ValueError, plumbline.Calibration.load, broken)
    assert "(3, 3), not (2, 2)" in error(ValueError, plumbline.Calibration.from_matrix, np.eye(2))
    nan = np.eye(3)
    nan[1, 2] = np.nan
    assert "R_ic[1][2]: must be a finite number, got NaN" in error(ValueError, plumbline.Calibration.from_matrix, nan)
    assert "R_ic" in error(ValueError, plumbline.Calibration.from_matrix, 2 * np.eye(3))
    # Array-like, as the stubs say: nested lists and float32 arrays are matrices too.
    listed = plumbline.Calibration.from_matrix([[1, 0, 0], [0, 0, 1], [0, -1, 0]])
    assert np.array_equal(listed.R_ic, plumbline.Calibration.from_matrix(np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]], np.float32)).R_ic)
    assert "not an array of numbers" in error(ValueError, plumbline.Calibration.from_matrix, [[1, 0, 0], [0, 1]])
    # A matrix a little off a rotation is re-orthonormalised, and what to_dict and save give is
    # that rotation, not the matrix given (another tool reading the file would get a non-rotation).
    near = plumbline.Calibration.from_matrix(np.eye(3) + 1e-4)
    assert np.array_equal(np.array(near.to_dict()["R_ic"]), near.R_ic)
    near.save(tmp_path / "near.json")
    saved = np.array(json.loads((tmp_path / "near.json").read_text())["R_ic"])
    assert np.abs(saved @ saved.T - np.eye(3)).max() < 1e-12
    assert "both" in error(ValueError, plumbline.detect, bars(240, 320), cam, calibration=cal, backend="cpu")
    assert "outside" in error(ValueError, plumbline.Corrector(cam, cal, backend="cpu").homography, 89.0, 60.0)


def test_a_fit_canvas_over_the_budget_is_refused_and_the_budget_raised(small):
    _, cam, cal = small
    # The "fit" canvas of a tilted view is larger than the frame; a budget under it is refused by
    # the argument that sets it (which Python lacked: the message named an argument that was not).
    fit = plumbline.Corrector(cam, cal, backend="cpu", canvas="fit")
    w, h = fit.output_size(3.0, 2.0)
    assert w * h > 320 * 240
    tight = plumbline.Corrector(cam, cal, backend="cpu", canvas="fit", max_megapixels=320 * 240 / 1e6)
    frame = random_frame((240, 320), np.uint8, 5)
    assert error(ValueError, tight.correct, frame, 3.0, 2.0).startswith("max_megapixels: ")
    roomy = plumbline.Corrector(cam, cal, backend="cpu", canvas="fit", max_megapixels=1.0)
    assert roomy.correct(frame, 3.0, 2.0).shape == (h, w)
    # Pickled with its budget; its repr names the canvas.
    again = pickle.loads(pickle.dumps(tight))
    assert error(ValueError, again.correct, frame, 3.0, 2.0).startswith("max_megapixels: ")
    assert 'canvas="fit"' in repr(roomy)


def test_out_may_be_an_array_this_package_returned(small, tmp_path):
    # Arrays read_image and correct return are the package's own memory (checked without reading
    # the process's mappings): levelled into, and refused where they are the frame itself.
    _, cam, cal = small
    c = plumbline.Corrector(cam, cal, backend="cpu")
    plumbline.write_image(tmp_path / "f.png", random_frame((240, 320), np.uint8, 6))
    frame, out = plumbline.read_image(tmp_path / "f.png"), plumbline.read_image(tmp_path / "f.png")
    assert c.correct(frame, 1.0, 2.0, out=out) is out
    assert np.array_equal(out, c.correct(frame, 1.0, 2.0))
    assert "shares memory" in error(ValueError, c.correct, frame, 1.0, 2.0, out=frame[:, :])


def test_angles_are_numbers_of_degrees_not_bools_or_strings(small):
    _, cam, cal = small
    c = plumbline.Corrector(cam, cal, backend="cpu")
    frame = random_frame((240, 320), np.uint8, 3)
    # True is 1 in Python: a flag passed where an angle belongs levelled the frame for 1 degree.
    assert "theta_deg" in error(TypeError, c.correct, frame, True, 2) and "bool" in error(TypeError, c.correct, frame, True, 2)
    assert "phi_deg" in error(TypeError, c.output_size, 1, "2")
    assert "theta_deg" in error(TypeError, c.homography, None, 2)
    # numpy scalars and ints are numbers.
    assert c.output_size(np.float32(1.5), np.int64(2)) == c.output_size(1.5, 2)


def test_too_few_lines_and_degenerate_tilts_are_refused(small):
    _, cam, _ = small
    lines = np.array([[100.0, 20.0, 101.0, 200.0]])
    assert "view 0" in error(ValueError, plumbline.calibrate, cam, [(1.0, 2.0, np.zeros((3, 5)))])
    message = error(ValueError, plumbline.calibrate, cam, [(1.0, 2.0, lines)])
    assert "degenerate" in message or "lines" in message
    # Lines as a list of lists are the same lines.
    assert error(ValueError, plumbline.calibrate, cam, [(1.0, 2.0, lines.tolist())]) == message
    # Views all at one reading are degenerate; one view given twice is refused as such.
    same = [(1.0, 2.0, np.repeat(lines, 5, axis=0) + [k, 0, k, 0]) for k in range(3)]
    assert "degenerate" in error(ValueError, plumbline.calibrate, cam, same)
    twice = error(ValueError, plumbline.calibrate, cam, [same[0], same[1], same[0]])
    assert "one view given twice" in twice and "view 0" in twice and "view 2" in twice
    assert "view 1" in error(ValueError, plumbline.calibrate, cam, [(1.0, 2.0, lines), (85.0, 80.0, lines)])
    # Readings are checked as correct() checks them, named by view: True reached the solver as 1.
    assert "view 0: theta_deg" in error(TypeError, plumbline.calibrate, cam, [(True, 2.0, lines)])
    assert "view 0: phi_deg" in error(TypeError, plumbline.calibrate, cam, [(1.0, "1.5", lines)])
    # Views loaded from JSON are lists: the same views; anything else is named.
    assert error(ValueError, plumbline.calibrate, cam, [[1.0, 2.0, lines.tolist()]]) == message
    assert "views[1]" in error(TypeError, plumbline.calibrate, cam, [(1.0, 2.0, lines), (1.0, 2.0)])
    # Complex endpoints lost their imaginary parts with only numpy's warning.
    assert "complex" in error(ValueError, plumbline.calibrate, cam, [(1.0, 2.0, lines + 1j)])


def test_batch_entries_are_the_command_line_batch_frames(tmp_path):
    # The entries a batch takes, in its natural order, as paths under the folder: hidden names and
    # other files left out; formats plumbline does not read and a folder with an image's name kept
    # (the batch names them failed where they have a reading, so the caller checks is_file()).
    for name in ("f10.png", "f2.JPG", ".hidden.png", "notes.txt", "g.webp"):
        (tmp_path / name).write_bytes(b"")
    (tmp_path / "sub.png").mkdir()
    got = plumbline.batch_entries(tmp_path)
    assert [p.name for p in got] == ["f2.JPG", "f10.png", "g.webp", "sub.png"]
    assert all(p.parent == tmp_path for p in got)
    assert "png" in plumbline.IMAGE_EXTENSIONS and "webp" not in plumbline.IMAGE_EXTENSIONS
    with pytest.raises(OSError, match="missing"):
        plumbline.batch_entries(tmp_path / "missing")


def test_images_round_trip_and_damaged_files_are_refused(tmp_path):
    for shape, dtype, ext in [((30, 40), np.uint8, "pgm"), ((30, 40, 3), np.uint16, "ppm"), ((30, 40, 4), np.uint8, "png"), ((30, 40, 2), np.uint16, "png")]:
        frame = random_frame(shape, dtype, 7)
        path = tmp_path / f"f.{ext}"
        plumbline.write_image(path, frame)
        back = plumbline.read_image(path)
        assert back.dtype == dtype and np.array_equal(back, frame)
    whole = (tmp_path / "f.png").read_bytes()
    (tmp_path / "cut.png").write_bytes(whole[: len(whole) // 2])
    assert "ends early" in error(ValueError, plumbline.read_image, tmp_path / "cut.png")
    assert "cut.png" in error(ValueError, plumbline.read_image, tmp_path / "cut.png")
    assert "JPEG holds" in error(ValueError, plumbline.write_image, tmp_path / "x.jpg", np.zeros((4, 4, 4), np.uint8))
    big = tmp_path / "big.pgm"
    big.write_bytes(b"P5\n20000 20000\n255\n")
    assert "budget" in error(ValueError, plumbline.read_image, big, max_megapixels=100)


def png_chunks(data):
    """The (type, body) chunks of a PNG file's bytes."""
    chunks, at = [], 8
    while at < len(data):
        n = int.from_bytes(data[at : at + 4], "big")
        chunks.append((data[at + 4 : at + 8], data[at + 8 : at + 8 + n]))
        at += 12 + n
    return chunks


def png_chunk(kind, body):
    return len(body).to_bytes(4, "big") + kind + body + zlib.crc32(kind + body).to_bytes(4, "big")


def test_write_image_carries_a_files_profile_and_exif_made_true_of_the_frame(tmp_path):
    """The profile and EXIF block of the file a frame came from, put into a PNG by hand (iCCP,
    eXIf), are carried into the output: the profile as it was, the EXIF's orientation 6 written
    as 1 for an upright (levelled) frame and kept with upright=False."""
    frame = random_frame((30, 40, 3), np.uint8, 3)
    src = tmp_path / "src.png"
    plumbline.write_image(src, frame)
    profile = bytearray(i * 11 % 256 for i in range(600))
    profile[16:20] = b"RGB "
    profile[36:40] = b"acsp"
    # Little-endian EXIF: IFD0 with one entry, Orientation (SHORT) 6.
    exif = b"II*\0" + (8).to_bytes(4, "little") + (1).to_bytes(2, "little")
    exif += (0x0112).to_bytes(2, "little") + (3).to_bytes(2, "little") + (1).to_bytes(4, "little")
    exif += (6).to_bytes(2, "little") + b"\0\0" + (0).to_bytes(4, "little")
    data = src.read_bytes()
    ihdr_end = 8 + 12 + 13
    tagged = data[:ihdr_end] + png_chunk(b"iCCP", b"p\0\0" + zlib.compress(bytes(profile)))
    tagged += png_chunk(b"eXIf", exif) + data[ihdr_end:]
    src.write_bytes(tagged)
    for upright, orientation in [(True, 1), (False, 6)]:
        out = tmp_path / f"out_{upright}.png"
        plumbline.write_image(out, frame, metadata_from=src, upright=upright)
        chunks = dict(png_chunks(out.read_bytes()))
        name, rest = chunks[b"iCCP"].split(b"\0", 1)
        assert zlib.decompress(rest[1:]) == bytes(profile)
        assert int.from_bytes(chunks[b"eXIf"][18:20], "little") == orientation
        assert np.array_equal(plumbline.read_image(out), frame)
    plain = tmp_path / "plain.png"
    plumbline.write_image(plain, frame)
    assert b"iCCP" not in dict(png_chunks(plain.read_bytes()))
    assert "src.png" in error(ValueError, plumbline.write_image, src, frame, metadata_from=src)
    assert src.read_bytes() == tagged
    # A file that is no image (a readings CSV given by mistake) carried nothing without a word.
    csv = tmp_path / "readings.csv"
    csv.write_text("image,theta,phi\nsrc.png,1,2\n")
    message = error(ValueError, plumbline.write_image, tmp_path / "x.png", frame, metadata_from=csv)
    assert "readings.csv" in message and "is not an image" in message
    assert not (tmp_path / "x.png").exists()


def test_the_gpu_backend_agrees_with_the_cpu(small):
    """On lavapipe in CI (PLUMBLINE_REQUIRE_GPU=1 makes a missing adapter a failure, not a skip): the
    GPU kernel maps in f32, the CPU twin in f64, so on these noise frames (every pixel an edge, full
    range) a sample may differ where the two positions round apart: by at most one 8-bit level, or
    in 16-bit by what one step of the bilinear weights (2^-11) spans across the full range (32
    levels)."""
    _, cam, cal = small
    try:
        gpu = plumbline.Corrector(cam, cal, backend="gpu")
    except RuntimeError as e:
        if os.environ.get("PLUMBLINE_REQUIRE_GPU") == "1":
            raise
        pytest.skip(f"no GPU adapter: {e}")
    assert gpu.backend != "cpu"
    # "auto" passes over a software adapter (lavapipe) for the faster CPU twins, and says why.
    auto = plumbline.Corrector(cam, cal)
    if gpu.backend.endswith(", Cpu)"):
        assert auto.backend == "cpu" and "renders in software" in auto.fallback_reason, auto.fallback_reason
    else:
        assert auto.backend == gpu.backend and auto.fallback_reason is None
    cpu = plumbline.Corrector(cam, cal, backend="cpu")
    for shape, dtype in [((240, 320, 3), np.uint8), ((240, 320), np.uint16), ((240, 320, 4), np.uint8)]:
        frame = random_frame(shape, dtype, 11)
        a = gpu.correct(frame, 3.5, -2.25).astype(np.int64)
        b = cpu.correct(frame, 3.5, -2.25).astype(np.int64)
        differ = np.count_nonzero(a != b) / a.size
        print(f"{shape} {dtype.__name__}: {differ:.5f} of samples differ, largest {np.abs(a - b).max()}")
        tolerance = 1 if dtype == np.uint8 else 65536 >> 11
        assert np.abs(a - b).max() <= tolerance, (shape, differ)
        assert np.abs(a - b).mean() <= 0.25 * tolerance, (shape, differ)


def test_the_type_stubs_match_the_module():
    """mypy's stubtest compares __init__.pyi with the extension as it runs (23 differences were
    found by a probe: classes not final, __init__ stubbed where the runtime has __new__, no
    __all__)."""
    import subprocess
    import sys

    run = subprocess.run([sys.executable, "-m", "mypy.stubtest", "plumbline"], capture_output=True, text=True, cwd=os.path.dirname(os.path.abspath(__file__)))
    assert run.returncode == 0, run.stdout + run.stderr
