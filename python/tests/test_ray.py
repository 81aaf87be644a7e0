"""Ray Data levelling (python/examples/ray_level.py) on a local cluster of 2 workers: every frame of
the folder written, byte for byte what `plumbline correct --readings` writes."""

import importlib.util
import os
import shutil

import pytest

from conftest import ROOT

if os.environ.get("PLUMBLINE_REQUIRE_RAY") == "1":
    import ray
else:
    ray = pytest.importorskip("ray")

spec = importlib.util.spec_from_file_location("ray_level", ROOT / "python" / "examples" / "ray_level.py")
ray_level = importlib.util.module_from_spec(spec)
spec.loader.exec_module(ray_level)


@pytest.fixture(scope="module")
def cluster():
    ray.init(num_cpus=2, include_dashboard=False, runtime_env={"env_vars": {"RAYON_NUM_THREADS": "1"}})
    yield
    ray.shutdown()


def test_ray_data_levels_a_folder_as_the_cli_does(cluster, scene, run_cli, tmp_path):
    camera, calib, views = scene
    folder = tmp_path / "frames"
    folder.mkdir()
    chosen = views[:4]
    for path, _, _ in chosen:
        shutil.copy(path, folder / path.name)
    readings = tmp_path / "readings.csv"
    readings.write_text("image,theta,phi\n" + "".join(f"{p.name},{t!r},{f!r}\n" for p, t, f in chosen))
    cli_out = tmp_path / "cli"
    run_cli(
        "correct", "--backend", "cpu", "--camera", camera, "--calib", calib,
        "--readings", readings, "--input", folder, "--output", cli_out,
    )
    items = ray_level.frames(folder, readings)
    assert [os.path.basename(i["path"]) for i in items] == sorted(p.name for p, _, _ in chosen)
    out = tmp_path / "ray"
    written = ray_level.level_with_ray(items, camera, calib, out, workers=2, backend="cpu")
    assert [os.path.basename(w) for w in written] == sorted(p.name for p, _, _ in chosen)
    for name in (p.name for p, _, _ in chosen):
        assert (out / name).read_bytes() == (cli_out / name).read_bytes(), name
    # A frame without a reading is refused by name, as the command-line batch refuses it.
    shutil.copy(chosen[0][0], folder / "unnamed.jpg")
    with pytest.raises(ValueError, match="unnamed.jpg"):
        ray_level.frames(folder, readings)


def test_the_example_never_writes_over_its_input_folder(tmp_path):
    # Each levelled frame is written under its input's name: the input folder, or one inside it,
    # is refused before any frame is read.
    (tmp_path / "in" / "sub").mkdir(parents=True)
    for out in [tmp_path / "in", tmp_path / "in" / "sub", tmp_path / "in" / ".." / "in"]:
        with pytest.raises(ValueError, match="its frames would be overwritten"):
            ray_level.check_output_folder(tmp_path / "in", out)
    ray_level.check_output_folder(tmp_path / "in", tmp_path / "out")
