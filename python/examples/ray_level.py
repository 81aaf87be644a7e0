"""Level a folder of frames with Ray Data: one plumbline.Corrector per worker, opened once.

    python python/examples/ray_level.py --camera CAM --calib CALIB --readings READINGS.csv \
        --input DIR --output OUTDIR [--workers 2] [--backend cpu|gpu|auto] [--address ADDR] [--loop]

The frames are the images of DIR, each with its reading from READINGS.csv (joined by file name, as
`plumbline correct --readings` joins them; a frame without one is refused); each levelled frame is written to OUTDIR under its own name, whole or not at
all, the same bytes as `plumbline correct --readings READINGS.csv --input DIR --output OUTDIR`
writes. `map_batches` runs the callable class `Leveller` on an actor pool of `--workers` actors: each
holds one Corrector (and its GPU device, with --backend gpu) for all the frames it levels.

Without --address, a local Ray cluster of --workers CPUs is started; with --address (e.g.
`ray://head:10001` or `auto` on a cluster node) the same job runs on a multi-node cluster, where every
node needs the `plumbline` package installed and DIR / OUTDIR on a shared file system. --loop also
times the plain single-process loop over the same frames and prints both throughputs.
"""

import argparse
import os
import pathlib
import time

import numpy as np

import plumbline


class Leveller:
    """Levels a batch of frames named by path with one Corrector held for the actor's lifetime."""

    def __init__(self, camera, calib, output_dir, backend="cpu"):
        self.corrector = plumbline.Corrector(
            plumbline.Camera.load(camera), plumbline.Calibration.load(calib), backend=backend
        )
        self.output_dir = pathlib.Path(output_dir)

    def __call__(self, batch):
        written = []
        for path, theta, phi in zip(batch["path"], batch["theta"], batch["phi"]):
            frame = plumbline.read_image(path)
            levelled = self.corrector.correct(frame, float(theta), float(phi))
            target = self.output_dir / os.path.basename(path)
            # The input's ICC profile and EXIF carried over, as the command line carries them.
            plumbline.write_image(target, levelled, metadata_from=path)
            written.append(str(target))
        return {"output": np.array(written)}


def frames(input_dir, readings):
    """The frames of `input_dir` in the command-line batch's order (`plumbline.batch_entries`: the
    JPEG names .jfif/.jpe/.jif too, hidden names such as macOS's `._a.jpg` left out, frame2 before
    frame10), each with its reading from `readings` (joined by file name). As the command-line batch,
    a frame without a reading is refused by name, and so is an entry with a reading that is not a
    frame plumbline reads (a .webp, a folder)."""
    by_name = {name: (theta, phi) for name, theta, phi in plumbline.read_readings(readings)}
    rows = []
    for path in map(pathlib.Path, plumbline.batch_entries(input_dir)):
        readable = path.suffix.lower().lstrip(".") in plumbline.IMAGE_EXTENSIONS and path.is_file()
        if path.name not in by_name:
            if readable:
                raise ValueError(f"frame {path.name}: has no reading in {readings}")
            continue
        if not readable:
            raise ValueError(
                f"frame {path.name}: has a reading in {readings} but is not an image file plumbline "
                f"reads ({', '.join(plumbline.IMAGE_EXTENSIONS)})"
            )
        theta, phi = by_name[path.name]
        rows.append({"path": str(path), "theta": theta, "phi": phi})
    return rows


def check_output_folder(input_dir, output_dir):
    """Refuses an output folder that is the input folder, or lies inside it, as the command line
    refuses it: each levelled frame is written under its input's name, so it would replace it."""
    src = pathlib.Path(input_dir).resolve()
    dst = pathlib.Path(output_dir).resolve()
    if dst == src or src in dst.parents or (dst.exists() and os.path.samefile(src, dst)):
        raise ValueError(
            f"{output_dir}: is the input folder {input_dir} or lies inside it: its frames would be "
            "overwritten; write the output elsewhere"
        )


def level_with_ray(items, camera, calib, output_dir, workers=2, backend="cpu"):
    """Levels `items` (dicts of path, theta, phi) on the running Ray cluster; returns the outputs."""
    import ray

    os.makedirs(output_dir, exist_ok=True)
    ds = ray.data.from_items(items)
    done = ds.map_batches(
        Leveller,
        fn_constructor_args=(str(camera), str(calib), str(output_dir), backend),
        batch_size=1,
        concurrency=workers,
        num_cpus=1,
    )
    return sorted(row["output"] for row in done.take_all())


def level_in_a_loop(items, camera, calib, output_dir, backend="cpu"):
    """The same job in this process, one frame after the other."""
    os.makedirs(output_dir, exist_ok=True)
    leveller = Leveller(str(camera), str(calib), str(output_dir), backend)
    out = []
    for item in items:
        out.extend(leveller({k: [v] for k, v in item.items()})["output"])
    return sorted(out)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--camera", required=True)
    p.add_argument("--calib", required=True)
    p.add_argument("--readings", required=True)
    p.add_argument("--input", required=True)
    p.add_argument("--output", required=True)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--backend", default="cpu")
    p.add_argument("--address", default=None, help="a running Ray cluster (default: start a local one)")
    p.add_argument("--loop", action="store_true", help="also time the single-process loop")
    a = p.parse_args()
    check_output_folder(a.input, a.output)
    if a.loop:
        check_output_folder(a.input, a.output + "-loop")
    items = frames(a.input, a.readings)
    try:
        import ray
    except ImportError:
        if not a.loop:
            raise SystemExit(
                "ray_level.py: Ray is not installed (pip install 'ray[data]'); "
                "--loop levels the frames in this process without it"
            ) from None
        print("ray_level.py: Ray is not installed (pip install 'ray[data]'): the loop only")
        time_the_loop(items, a)
        return
    if a.address:
        ray.init(address=a.address)
    else:
        # Each worker's warp on one thread: the workers are the parallelism.
        ray.init(
            num_cpus=a.workers,
            include_dashboard=False,
            runtime_env={"env_vars": {"RAYON_NUM_THREADS": "1"}},
        )
    level_with_ray(items[:1], a.camera, a.calib, a.output, 1, a.backend)  # warm the workers' imports
    t = time.perf_counter()
    out = level_with_ray(items, a.camera, a.calib, a.output, a.workers, a.backend)
    ray_s = time.perf_counter() - t
    print(f"ray: {len(out)} frames in {ray_s:.2f} s, {len(out) / ray_s:.2f} frames/s on {a.workers} workers")
    ray.shutdown()
    if a.loop:
        time_the_loop(items, a)


def time_the_loop(items, a):
    """Levels `items` in this process into the folder `--output` + "-loop", printing the rate."""
    t = time.perf_counter()
    loop = level_in_a_loop(items, a.camera, a.calib, a.output + "-loop", a.backend)
    loop_s = time.perf_counter() - t
    print(f"loop: {len(loop)} frames in {loop_s:.2f} s, {len(loop) / loop_s:.2f} frames/s in one process")


if __name__ == "__main__":
    main()
