"""The Ray example's own parts that need no Ray (python/examples/ray_level.py): the frames it takes
are the command-line batch's, what it writes carries the inputs' metadata as the command line's
output does, and without Ray it says so in one line (or levels in one process with --loop)."""

import importlib.util
import os
import shutil
import subprocess
import sys

import pytest

from conftest import ROOT

EXAMPLE = ROOT / "python" / "examples" / "ray_level.py"
spec = importlib.util.spec_from_file_location("ray_level_parts", EXAMPLE)
ray_level = importlib.util.module_from_spec(spec)
spec.loader.exec_module(ray_level)

# Pillow writes the test frames' metadata; the test extra installs it (a skip hid this file in CI).
import PIL.Image as PIL  # noqa: E402


def jpeg_with_metadata(source, target):
    """`source` saved as a JPEG carrying EXIF (Make, Model) and an sRGB ICC profile."""
    from PIL import ImageCms

    img = PIL.open(source).convert("RGB")
    exif = PIL.Exif()
    exif[0x010F] = "ProbeMake"
    exif[0x0110] = "ProbeModel"
    icc = ImageCms.ImageCmsProfile(ImageCms.createProfile("sRGB")).tobytes()
    img.save(target, quality=92, exif=exif.tobytes(), icc_profile=icc)


def test_the_example_takes_the_batch_frames_and_keeps_their_metadata(scene, run_cli, tmp_path):
    camera, calib, views = scene
    folder = tmp_path / "frames"
    folder.mkdir()
    (a, ta, pa), (b, tb, pb) = views[0], views[1]
    jpeg_with_metadata(a, folder / "a.jpg")
    shutil.copy(b, folder / "b.jfif")  # Windows' name for a JPEG: a frame to the batch
    shutil.copy(b, folder / "._a.jpg")  # macOS's AppleDouble file: not a frame
    readings = tmp_path / "readings.csv"
    readings.write_text(f"image,theta,phi\na.jpg,{ta!r},{pa!r}\nb.jfif,{tb!r},{pb!r}\n")
    items = ray_level.frames(folder, readings)
    assert [os.path.basename(i["path"]) for i in items] == ["a.jpg", "b.jfif"]
    cli_out = tmp_path / "cli"
    run_cli(
        "correct", "--backend", "cpu", "--camera", camera, "--calib", calib,
        "--readings", readings, "--input", folder, "--output", cli_out,
    )
    out = tmp_path / "loop"
    written = ray_level.level_in_a_loop(items, camera, calib, out, backend="cpu")
    assert [os.path.basename(w) for w in written] == ["a.jpg", "b.jfif"]
    for name in ("a.jpg", "b.jfif"):
        assert (out / name).read_bytes() == (cli_out / name).read_bytes(), name
    kept = PIL.open(out / "a.jpg")
    assert kept.getexif().get(0x010F) == "ProbeMake" and kept.info.get("icc_profile")
    # An entry with a reading that is no frame plumbline reads is refused by name, as the
    # command-line batch names it failed (dropped without a word, the job looked whole).
    PIL.open(b).save(folder / "c.webp")
    readings.write_text(readings.read_text() + f"c.webp,{tb!r},{pb!r}\n")
    with pytest.raises(ValueError, match="c.webp"):
        ray_level.frames(folder, readings)


def run_without_ray(*args):
    """The example's main with `import ray` failing, as where Ray is not installed."""
    code = (
        "import runpy, sys; sys.modules['ray'] = None; "
        f"sys.argv = ['ray_level.py', *{list(map(str, args))!r}]; "
        f"runpy.run_path({str(EXAMPLE)!r}, run_name='__main__')"
    )
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)


def test_without_ray_the_example_says_so_or_levels_in_a_loop(scene, tmp_path):
    camera, calib, views = scene
    folder = tmp_path / "in"
    folder.mkdir()
    path, theta, phi = views[0]
    shutil.copy(path, folder / path.name)
    readings = tmp_path / "r.csv"
    readings.write_text(f"image,theta,phi\n{path.name},{theta!r},{phi!r}\n")
    common = ["--camera", camera, "--calib", calib, "--readings", readings, "--input", folder]
    done = run_without_ray(*common, "--output", tmp_path / "out")
    assert done.returncode != 0
    assert "Ray is not installed" in done.stderr and "Traceback" not in done.stderr, done.stderr
    assert not (tmp_path / "out").exists()
    done = run_without_ray(*common, "--output", tmp_path / "out", "--loop")
    assert done.returncode == 0, done.stderr
    assert "loop: 1 frames" in done.stdout, done.stdout
    assert (tmp_path / "out-loop" / path.name).is_file()
