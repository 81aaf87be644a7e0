//! A fuzzer of the `plumbline` binary: valid command lines of every command (`calibrate` from
//! observations and from images, `detect`, `correct` on one frame and on a folder, `warp`,
//! `simulate --observations`, `calibrate-camera`, `import-camera`, `evaluate`, `compare`) are
//! mutated (flags dropped, doubled, reordered, borrowed from another command, left without their
//! value; values swapped for hostile ones: `nan`, `-1`, `1e309`, `0x0`, `99999x99999`, empty, a
//! folder, a missing path, a device, an input's own path as an output) and so are their input files
//! (truncated, bytes and numbers mutated, emptied, swapped for another file, deleted, replaced by a
//! folder), in a fresh folder per run.
//!
//! Each run must end within the timeout with status 0, 1 or 2 (never a panic's 101, never a
//! signal), say why it failed in exactly one `error: ` line on stderr (besides the `note: ` lines
//! and the CPU-fallback line that the tool documents, and the per-frame lines of a folder
//! `correct`), leave clap's own usage errors (status 2) in clap's format, leave every input file
//! as it was (same content, same kind: a device stays a device), leave no `.tmp-` file behind, and
//! refuse an input image that was cut short. The unmutated command lines must succeed.
//!
//! The child runs under `ulimit -v` (6 GiB), so an allocation the input should never have asked for
//! shows as an abort rather than as the machine's OOM killer.
//!
//! Output paths are always relative to the run's folder: the fuzzer never names a path outside it
//! (as root, an atomic write "to /dev/null" would replace the system's /dev/null; `devnull` here is
//! a device node made in the run's folder).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::hash::{DefaultHasher, Hasher};
use std::os::unix::fs::FileTypeExt;
use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use plumbline::geometry::Reading;
use plumbline::image::{write_image, PixelFormat};
use plumbline::io;
use plumbline::solve::{calibrate, SolverOptions};
use plumbline::synth::{self, Rng, SceneOptions};

use super::parsers::card;
use super::{below, case_rng, chance, env_number, failures_dir, mutate, pick, replay, seed, shape};
use crate::util::TempDir;

/// Runs in a normal test run.
const DEFAULT_RUNS: f64 = 250.0;
/// Runs of the sweep of single hostile values in a normal test run (an even sample).
const DEFAULT_SWEEP_RUNS: f64 = 100.0;
/// Seconds after which a run is a hang.
const DEFAULT_TIMEOUT_S: f64 = 20.0;
/// The child's address-space limit, KiB.
const MEMORY_LIMIT_KIB: u64 = 6 << 20;
/// Share of the runs on the GPU backend (the rest on the CPU twins, which start faster).
const GPU_SHARE: f64 = 0.12;

/// What a command-line value is, which picks its hostile replacements.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Kind {
    Input,
    InputDir,
    Output,
    OutputDir,
    Backend,
    Number,
    Count,
    Size,
    Board,
    Tilt,
    Initial,
    Scale,
    Switch,
    /// Positional input files (image lists).
    Positional,
}

/// A flag with its values (or positional values, `flag` empty).
#[derive(Clone, Debug)]
struct Group {
    flag: &'static str,
    values: Vec<String>,
    kind: Kind,
}

/// A valid command line.
struct Template {
    name: &'static str,
    subcommand: &'static str,
    groups: Vec<Group>,
    /// How often it is picked, relative to the others.
    weight: u32,
}

fn g(flag: &'static str, kind: Kind, values: &[&str]) -> Group {
    Group {
        flag,
        values: values.iter().map(|v| v.to_string()).collect(),
        kind,
    }
}

fn t(name: &'static str, subcommand: &'static str, weight: u32, groups: Vec<Group>) -> Template {
    Template {
        name,
        subcommand,
        groups,
        weight,
    }
}

fn templates() -> Vec<Template> {
    use Kind::*;
    let cpu = || g("--backend", Backend, &["cpu"]);
    let cam = || g("--camera", Input, &["camera.json"]);
    let boards = &[
        "board/left01.jpg",
        "board/left02.jpg",
        "board/left03.jpg",
        "board/left04.jpg",
    ];
    vec![
        t(
            "calibrate --observations",
            "calibrate",
            3,
            vec![
                cam(),
                g("--observations", Input, &["obs.json"]),
                g("--initial", Initial, &["1,0,0,0,0,1,0,-1,0"]),
                g("--output", Output, &["out-calib.json"]),
            ],
        ),
        t(
            "calibrate --observations --initial FILE",
            "calibrate",
            2,
            vec![
                cam(),
                g("--observations", Input, &["obs.json"]),
                g("--initial", Input, &["rotation.json"]),
                g("--no-robust", Switch, &[]),
                g("--output", Output, &["out-calib.json"]),
            ],
        ),
        t(
            "calibrate --images",
            "calibrate",
            3,
            vec![
                cpu(),
                cam(),
                g("--images", InputDir, &["views"]),
                g("--readings", Input, &["readings.csv"]),
                g("--min-length", Number, &["60"]),
                g("--observations-out", Output, &["out-obs.json"]),
                g("--output", Output, &["out-calib.json"]),
            ],
        ),
        t(
            "detect",
            "detect",
            3,
            vec![
                cpu(),
                cam(),
                g("--calib", Input, &["calib.json"]),
                g("--readings", Input, &["readings.csv"]),
                g("--min-length", Number, &["40"]),
                g("--overlay", OutputDir, &["overlays"]),
                g("--output", Output, &["out-obs.json"]),
                g("", Positional, &["views/view01.jpg", "views/view02.jpg"]),
            ],
        ),
        t(
            "correct",
            "correct",
            4,
            vec![
                cpu(),
                cam(),
                g("--calib", Input, &["calib.json"]),
                g("--tilt", Tilt, &["2.75,-4.4"]),
                g("--input", Input, &["frame.jpg"]),
                g("--output", Output, &["out.png"]),
                g("--homography-out", Output, &["out-h.json"]),
                g("--fit", Switch, &[]),
                g("--alpha", Number, &["2.5"]),
            ],
        ),
        t(
            "correct --crop",
            "correct",
            2,
            vec![
                cpu(),
                cam(),
                g("--calib", Input, &["rotation.json"]),
                g("--tilt", Tilt, &["-5°36'24\",2.5"]),
                g("--input", Input, &["frame.jpg"]),
                g("--output", Output, &["out.tif"]),
                g("--crop", Switch, &[]),
            ],
        ),
        t(
            "correct --readings",
            "correct",
            3,
            vec![
                cpu(),
                cam(),
                g("--calib", Input, &["calib.json"]),
                g("--readings", Input, &["readings.csv"]),
                g("--input", InputDir, &["views"]),
                g("--output", OutputDir, &["levelled"]),
                g("--fit", Switch, &[]),
            ],
        ),
        t(
            "correct --readings --counts-scale",
            "correct",
            1,
            vec![
                cpu(),
                cam(),
                g("--calib", Input, &["rotation.json"]),
                g("--readings", Input, &["counts.csv"]),
                g("--counts-scale", Scale, &["1/3600"]),
                g("--input", InputDir, &["views"]),
                g("--output", OutputDir, &["levelled"]),
            ],
        ),
        t(
            "warp",
            "warp",
            3,
            vec![
                cpu(),
                g("--homography", Input, &["h.json"]),
                g("--input", Input, &["small.png"]),
                g("--output", Output, &["out.png"]),
                g("--size", Size, &["64x40"]),
            ],
        ),
        t(
            "warp PNM",
            "warp",
            1,
            vec![
                cpu(),
                g("--homography", Input, &["h.json"]),
                g("--input", Input, &["small.pgm"]),
                g("--output", Output, &["out.pgm"]),
            ],
        ),
        t(
            "simulate --observations",
            "simulate",
            2,
            vec![
                cpu(),
                cam(),
                g("--observations", Input, &["obs.json"]),
                g("--groups", Count, &["2"]),
                g("--images", Count, &["3"]),
                g("--repetitions", Count, &["2"]),
                g("--noise-px", Number, &["1"]),
                g("--seed", Count, &["7"]),
                g("--output", OutputDir, &["sim"]),
            ],
        ),
        t(
            "calibrate-camera",
            "calibrate-camera",
            2,
            vec![
                g("--board", Board, &["9x6"]),
                g("--square", Number, &["0.025"]),
                g("--output", Output, &["out-cam.json"]),
                g("", Positional, boards),
            ],
        ),
        t(
            "import-camera YAML",
            "import-camera",
            2,
            vec![
                g("--opencv", Input, &["left.yml"]),
                g("--output", Output, &["out-cam.json"]),
            ],
        ),
        t(
            "import-camera JSON",
            "import-camera",
            1,
            vec![
                g("--opencv", Input, &["left.json"]),
                g("--output", Output, &["out-cam.json"]),
            ],
        ),
        t(
            "evaluate",
            "evaluate",
            1,
            vec![
                cpu(),
                cam(),
                g("--images", InputDir, &["views"]),
                g("--readings", Input, &["readings.csv"]),
                g("--output", OutputDir, &["eval"]),
            ],
        ),
        t(
            "compare",
            "compare",
            1,
            vec![
                cpu(),
                cam(),
                g("--images", InputDir, &["views"]),
                g("--readings", Input, &["readings.csv"]),
                g("--output", OutputDir, &["cmp"]),
            ],
        ),
    ]
}

fn long_name() -> String {
    "a".repeat(300)
}

/// Hostile values for a value of `kind`.
fn hostile(kind: Kind) -> Vec<String> {
    use Kind::*;
    let list: &[&str] = match kind {
        Input | Positional => &[
            "missing.json",
            "",
            ".",
            "views",
            "devnull",
            "camera.json",
            "frame.jpg",
            "readings.csv",
            "obs.json",
            "h.json",
            "small.png",
            "small.tif",
            "views/view01.jpg",
            "left.yml",
            "nodir/x.json",
            "board",
            "calib.json",
        ],
        InputDir => &[
            ".",
            "missing",
            "",
            "devnull",
            "camera.json",
            "frame.jpg",
            "board",
            "views/",
            "views/view01.jpg",
            "views/../views",
        ],
        Output => &[
            "devnull",
            ".",
            "views",
            "",
            "nodir/out.json",
            "out.xyz",
            "out.jpg",
            "out",
            "views/",
            "views/new.png",
            "out.pgm",
            "out-calib.json",
        ],
        OutputDir => &[
            "views",
            ".",
            "board",
            "camera.json",
            "devnull",
            "",
            "nodir/deeper",
            "frame.jpg",
            "views/",
        ],
        Backend => &["gpu", "auto", "", "GPU", "tpu", "cpu,gpu"],
        Number => &[
            "nan", "NaN", "-1", "0", "-0", "1e309", "-1e309", "inf", "1e-320", "", "abc", "1e308",
            "-5e-324", "99999", "5", "0x10", "1,5",
        ],
        // No huge counts: a billion repetitions is a long run that was asked for, not a hang.
        Count => &[
            "0",
            "1",
            "-1",
            "",
            "nan",
            "18446744073709551616",
            "3",
            "1e3",
            "x",
        ],
        Size => &[
            "0x0",
            "99999x99999",
            "65536x65536",
            "65536x1",
            "1x1",
            "x",
            "",
            "4x",
            "-1x5",
            "4294967296x1",
            "70000x1",
            "3x99999",
            "64X40",
            " 64 x 40 ",
            "1e3x2",
        ],
        Board => &[
            "0x0",
            "1x1",
            "2x2",
            "99999x99999",
            "6x9",
            "",
            "x",
            "-9x6",
            "100x100",
            "3x2",
            "65536x65536",
        ],
        Tilt => &[
            "nan,0",
            "1e309,0",
            "90,90",
            "0",
            "",
            "1,2,3",
            "45,45",
            "89.9999,0",
            "−1,−1",
            "1,",
            ",1",
            "0x0",
            "inf,inf",
            "-0,-0",
            "5°60',0",
            "1e-320,1e-320",
            "180,0",
            "NaN°,1",
        ],
        Initial => &[
            "nan,0,0,0,0,0,0,0,0",
            "1,0,0,0,1,0,0,0,1",
            "2,0,0,0,2,0,0,0,2",
            "1,2,3",
            "",
            "rotation.json",
            "camera.json",
            "missing.json",
            "1e309,0,0,0,1,0,0,0,1",
            "0,0,0,0,0,0,0,0,0",
            "-1,0,0,0,-1,0,0,0,-1",
            "devnull",
            "views",
        ],
        Scale => &[
            "1/0", "0", "-1/3600", "nan", "", "1e309", "3600", "1/-0", "0/0", "1/3600/2",
        ],
        Switch => &[],
    };
    let mut v: Vec<String> = list.iter().map(|s| s.to_string()).collect();
    v.push(long_name());
    v
}

/// Values any flag may get now and then.
const ANYWHERE: &[&str] = &["--", "-", "--help", "--version", "-x", "ü", "--output"];

/// Builds the shared files every run starts from, in `base`.
fn build_base(base: &Path) {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let copy = |from: &str, to: &str| {
        let dest = base.join(to);
        std::fs::create_dir_all(dest.parent().expect("parent")).expect("mkdir");
        std::fs::copy(root.join(from), dest).unwrap_or_else(|e| panic!("{from}: {e}"));
    };
    copy("assets/scene/camera.json", "camera.json");
    copy("assets/scene/readings.csv", "readings.csv");
    copy("assets/scene/truth.json", "rotation.json");
    copy("assets/scene/heldout/heldout.jpg", "frame.jpg");
    copy("assets/opencv/left.yml", "left.yml");
    copy("assets/opencv/left.json", "left.json");
    for i in 1..=6 {
        copy(
            &format!("assets/scene/view0{i}.jpg"),
            &format!("views/view0{i}.jpg"),
        );
    }
    for i in 1..=4 {
        copy(
            &format!("assets/chessboard/left0{i}.jpg"),
            &format!("board/left0{i}.jpg"),
        );
    }
    let rows =
        io::read_readings(&base.join("readings.csv"), &Default::default()).expect("readings");
    let mut counts = String::from("image,theta,phi\n");
    for r in &rows {
        let c = |deg: f64| (deg * 3600.0).round() as i64;
        let _ = writeln!(
            counts,
            "{},{},{}",
            r.image,
            c(r.reading.theta_deg),
            c(r.reading.phi_deg)
        );
    }
    std::fs::write(base.join("counts.csv"), counts).expect("counts");
    // Observations of the scene camera at the views' readings, and their calibration.
    let cam = io::read_camera(&base.join("camera.json")).expect("camera");
    let r_ic = io::read_calibration(&base.join("rotation.json"))
        .expect("truth")
        .r_ic;
    let readings: Vec<Reading> = rows.iter().take(6).map(|r| r.reading).collect();
    let (views, _) =
        synth::synthetic_observations(&cam, &r_ic, &readings, &SceneOptions::default(), 5)
            .expect("views");
    io::write_observations(&base.join("obs.json"), &views).expect("obs");
    let cal = calibrate(&cam, &views, &SolverOptions::default()).expect("calibrate");
    io::write_calibration(&base.join("calib.json"), &cal, &views).expect("calib");
    let h = serde_json::json!({"H": [[0.98, 0.05, 2.5], [-0.04, 1.01, -1.5], [1e-4, -2e-4, 1.0]]});
    std::fs::write(base.join("h.json"), io::json_text(&h)).expect("h");
    for (format, name) in [
        (PixelFormat::Rgba16, "small.png"),
        (PixelFormat::Rgb8, "small.tif"),
        (PixelFormat::Gray8, "small.pgm"),
    ] {
        write_image(&card(format, 48, 36), &base.join(name)).expect("small image");
    }
}

/// The files under `dir`, relative, each with its kind and content hash.
fn snapshot(dir: &Path) -> BTreeMap<String, (char, u64)> {
    fn walk(root: &Path, dir: &Path, out: &mut BTreeMap<String, (char, u64)>) {
        let Ok(entries) = std::fs::read_dir(dir) else {
            return;
        };
        for e in entries.flatten() {
            let p = e.path();
            let rel = p
                .strip_prefix(root)
                .expect("under root")
                .to_string_lossy()
                .into_owned();
            let Ok(meta) = std::fs::symlink_metadata(&p) else {
                continue;
            };
            let ft = meta.file_type();
            if ft.is_dir() {
                out.insert(rel, ('d', 0));
                walk(root, &p, out);
            } else if ft.is_file() {
                let mut h = DefaultHasher::new();
                h.write(&std::fs::read(&p).unwrap_or_default());
                out.insert(rel, ('f', h.finish()));
            } else if ft.is_symlink() {
                out.insert(rel, ('l', 0));
            } else if ft.is_char_device() {
                out.insert(rel, ('c', 0));
            } else {
                out.insert(rel, ('?', 0));
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(dir, dir, &mut out);
    out
}

/// A change to one input file of a run.
#[derive(Clone, Debug)]
enum FileChange {
    Bytes(Vec<u8>),
    Delete,
    Folder,
}

/// One run, fully decided before anything runs (so a failing run can be rebuilt for keeping).
struct Plan {
    run: u64,
    template: usize,
    groups: Vec<Group>,
    /// What was changed, in words.
    changes: Vec<String>,
    files: Vec<(String, FileChange)>,
    /// Set when the run must fail (an input image was cut short): the image, and how it was cut.
    must_fail: Option<(String, String)>,
}

impl Plan {
    fn args(&self, templates: &[Template]) -> Vec<String> {
        let mut v = vec![templates[self.template].subcommand.to_string()];
        for gr in &self.groups {
            if !gr.flag.is_empty() {
                v.push(gr.flag.to_string());
            }
            v.extend(gr.values.iter().cloned());
        }
        v
    }

    fn line(&self, templates: &[Template]) -> String {
        let words: Vec<String> = self.args(templates).iter().map(|a| quote(a)).collect();
        format!("plumbline {}", words.join(" "))
    }
}

/// A word as a shell would need it.
fn quote(a: &str) -> String {
    let plain = !a.is_empty()
        && a.chars()
            .all(|c| c.is_ascii_alphanumeric() || "_./,=:+-".contains(c));
    if plain {
        a.to_string()
    } else {
        format!("'{}'", a.replace('\'', "'\\''"))
    }
}

/// The files a template reads: those its input values name, and those in the folders they name.
fn input_files(groups: &[Group], base: &Path) -> Vec<String> {
    let mut out = Vec::new();
    for gr in groups {
        if !matches!(gr.kind, Kind::Input | Kind::InputDir | Kind::Positional) {
            continue;
        }
        for v in &gr.values {
            let p = base.join(v);
            if p.is_file() {
                out.push(v.clone());
            } else if p.is_dir() && !v.is_empty() && v != "." {
                let mut inside: Vec<String> = std::fs::read_dir(&p)
                    .into_iter()
                    .flatten()
                    .flatten()
                    .map(|e| {
                        format!(
                            "{}/{}",
                            v.trim_end_matches('/'),
                            e.file_name().to_string_lossy()
                        )
                    })
                    .collect();
                inside.sort();
                out.extend(inside);
            }
        }
    }
    out.sort();
    out.dedup();
    out
}

fn is_image(name: &str) -> bool {
    [".jpg", ".png", ".tif", ".pgm"]
        .iter()
        .any(|e| name.ends_with(e))
}

/// Mutates the command line once; returns what it did.
fn mutate_args(rng: &mut Rng, groups: &mut Vec<Group>, all: &[Template], base: &Path) -> String {
    let n = groups.len();
    if n == 0 {
        return "nothing left to mutate".into();
    }
    let i = below(rng, n);
    // Mostly hostile values and outputs aimed at inputs: they get past clap to the tool itself.
    match below(rng, 15) {
        0 => {
            let gr = groups.remove(i);
            format!("dropped {}", describe(&gr))
        }
        1 => {
            let gr = groups[i].clone();
            groups.insert(below(rng, n + 1), gr.clone());
            format!("doubled {}", describe(&gr))
        }
        2 => {
            let j = below(rng, n);
            groups.swap(i, j);
            "reordered two flags".into()
        }
        3..=8 => {
            let gr = &mut groups[i];
            if gr.values.is_empty() {
                return format!("kept {}", gr.flag);
            }
            let k = below(rng, gr.values.len());
            let list = hostile(gr.kind);
            gr.values[k] = if list.is_empty() || chance(rng, 0.1) {
                pick(rng, ANYWHERE).to_string()
            } else {
                pick(rng, &list).clone()
            };
            format!("{} value {:?}", flag_name(gr), gr.values[k])
        }
        9..=11 => {
            let inputs = input_files(groups, base);
            let outs: Vec<usize> = (0..n)
                .filter(|&j| matches!(groups[j].kind, Kind::Output | Kind::OutputDir))
                .collect();
            if outs.is_empty() || inputs.is_empty() {
                return "no output to aim at an input".into();
            }
            let o = *pick(rng, &outs);
            let others: Vec<usize> = outs.iter().copied().filter(|&j| j != o).collect();
            let target = if !others.is_empty() && chance(rng, 0.3) {
                groups[*pick(rng, &others)]
                    .values
                    .first()
                    .cloned()
                    .unwrap_or_default()
            } else {
                let dirs: Vec<String> = groups
                    .iter()
                    .filter(|gr| gr.kind == Kind::InputDir)
                    .flat_map(|gr| gr.values.clone())
                    .collect();
                if groups[o].kind == Kind::OutputDir && !dirs.is_empty() && chance(rng, 0.6) {
                    pick(rng, &dirs).clone()
                } else {
                    pick(rng, &inputs).clone()
                }
            };
            groups[o].values = vec![target.clone()];
            format!("{} aimed at {target:?}", flag_name(&groups[o]))
        }
        12 => {
            let other = pick(rng, all);
            let gr = pick(rng, &other.groups).clone();
            groups.insert(below(rng, n + 1), gr.clone());
            format!("added {} (from {})", describe(&gr), other.name)
        }
        13 => {
            let with: Vec<usize> = (0..n).filter(|&j| !groups[j].values.is_empty()).collect();
            if with.len() < 2 {
                return "no values to swap".into();
            }
            let (a, b) = (*pick(rng, &with), *pick(rng, &with));
            let (va, vb) = (groups[a].values.clone(), groups[b].values.clone());
            groups[a].values = vb;
            groups[b].values = va;
            format!(
                "swapped the values of {} and {}",
                flag_name(&groups[a]),
                flag_name(&groups[b])
            )
        }
        _ => {
            let gr = &mut groups[i];
            gr.values.clear();
            format!("{} without its value(s)", flag_name(gr))
        }
    }
}

fn flag_name(gr: &Group) -> &str {
    if gr.flag.is_empty() {
        "the positional images"
    } else {
        gr.flag
    }
}

fn describe(gr: &Group) -> String {
    let mut words = vec![gr.flag.to_string()];
    words.extend(gr.values.iter().map(|v| quote(v)));
    words.retain(|w| !w.is_empty());
    words.join(" ")
}

/// Mutates one input file; returns what it did, and (for a cut image) why the run must fail.
fn mutate_file(
    rng: &mut Rng,
    name: &str,
    base: &Path,
    corpus: &[Vec<u8>],
) -> (FileChange, String, Option<(String, String)>) {
    let original = std::fs::read(base.join(name)).expect("base file");
    let len = original.len();
    match below(rng, 9) {
        0 | 1 => {
            let cut = below(rng, len);
            let must = (is_image(name) && cut >= len / 10 && cut <= len * 9 / 10).then(|| {
                (
                    name.to_string(),
                    format!("{name} was cut to {cut} of {len} bytes"),
                )
            });
            let change = FileChange::Bytes(original[..cut].to_vec());
            (
                change,
                format!("truncated {name} to {cut} of {len} bytes"),
                must,
            )
        }
        2..=4 => {
            let mut data = original;
            let text = !is_image(name);
            let ops: Vec<&str> = (0..1 + below(rng, 4))
                .map(|_| mutate(rng, &mut data, corpus, text))
                .collect();
            let what = format!("mutated {name} ({})", ops.join(", "));
            (FileChange::Bytes(data), what, None)
        }
        5 => (
            FileChange::Bytes(Vec::new()),
            format!("emptied {name}"),
            None,
        ),
        6 => {
            let other = pick(rng, corpus).clone();
            let what = format!("replaced {name} by {} bytes of another input", other.len());
            (FileChange::Bytes(other), what, None)
        }
        7 => (FileChange::Delete, format!("deleted {name}"), None),
        _ => (
            FileChange::Folder,
            format!("replaced {name} by a folder"),
            None,
        ),
    }
}

/// Decides run `run`: the first runs are each template as it is; later ones mutate.
fn plan(run: u64, all: &[Template], base: &Path, corpus: &[Vec<u8>]) -> Plan {
    let mut rng = case_rng(seed(), "cli", run);
    let template = if (run as usize) < all.len() {
        run as usize
    } else {
        let total: u32 = all.iter().map(|t| t.weight).sum();
        let mut x = below(&mut rng, total as usize) as u32;
        all.iter()
            .position(|t| {
                let hit = x < t.weight;
                x = x.saturating_sub(t.weight);
                hit
            })
            .expect("a template")
    };
    let mut p = Plan {
        run,
        template,
        groups: all[template].groups.clone(),
        changes: Vec::new(),
        files: Vec::new(),
        must_fail: None,
    };
    if (run as usize) < all.len() {
        return p;
    }
    if chance(&mut rng, GPU_SHARE) {
        if let Some(gr) = p.groups.iter_mut().find(|gr| gr.flag == "--backend") {
            gr.values = vec!["gpu".into()];
            p.changes.push("--backend gpu".into());
        }
    }
    let (n_args, n_files) = match below(&mut rng, 20) {
        0..=8 => (1 + below(&mut rng, 2), 0),
        9..=15 => (0, 1),
        _ => (1, 1),
    };
    for _ in 0..n_args {
        let what = mutate_args(&mut rng, &mut p.groups, all, base);
        p.changes.push(what);
    }
    let files = input_files(&all[template].groups, base);
    for _ in 0..n_files {
        if files.is_empty() {
            break;
        }
        let name = pick(&mut rng, &files).clone();
        let (change, what, must) = mutate_file(&mut rng, &name, base, corpus);
        p.files.push((name, change));
        p.changes.push(what);
        p.must_fail = must;
    }
    if p.changes.len() != 1 {
        // A cut image must be refused when nothing else changed; with other changes the run
        // may stop earlier, for a reason of its own.
        p.must_fail = None;
    }
    p
}

/// Copies `base` into `dir` and applies the plan's file changes.
fn materialize(p: &Plan, base: &Path, dir: &Path) {
    fn copy_tree(from: &Path, to: &Path) {
        std::fs::create_dir_all(to).expect("mkdir");
        for e in std::fs::read_dir(from).expect("read base").flatten() {
            let dest = to.join(e.file_name());
            if e.path().is_dir() {
                copy_tree(&e.path(), &dest);
            } else {
                std::fs::copy(e.path(), dest).expect("copy");
            }
        }
    }
    copy_tree(base, dir);
    // A device node of our own for "/dev/null" (root only; elsewhere `devnull` is a missing path).
    let _ = Command::new("mknod")
        .arg(dir.join("devnull"))
        .args(["c", "1", "3"])
        .stderr(Stdio::null())
        .status();
    for (name, change) in &p.files {
        let path = dir.join(name);
        match change {
            FileChange::Bytes(b) => std::fs::write(&path, b).expect("write mutated file"),
            FileChange::Delete => std::fs::remove_file(&path).expect("delete"),
            FileChange::Folder => {
                std::fs::remove_file(&path).expect("delete");
                std::fs::create_dir(&path).expect("folder");
            }
        }
    }
}

/// How a run ended.
struct Ran {
    /// `None`: killed after the timeout.
    status: Option<ExitStatus>,
    stderr: String,
    took: Duration,
}

fn execute(args: &[String], dir: &Path, logs: &Path, timeout: Duration) -> Ran {
    let err_path = logs.join("stderr");
    let stdout = std::fs::File::create(logs.join("stdout")).expect("stdout log");
    let stderr = std::fs::File::create(&err_path).expect("stderr log");
    let started = Instant::now();
    let mut child = Command::new("sh")
        .arg("-c")
        .arg(r#"ulimit -v "$0" 2>/dev/null; exec "$@""#)
        .arg(MEMORY_LIMIT_KIB.to_string())
        .arg(env!("CARGO_BIN_EXE_plumbline"))
        .args(args)
        .current_dir(dir)
        .stdin(Stdio::null())
        .stdout(stdout)
        .stderr(stderr)
        .env("RUST_BACKTRACE", "0")
        .spawn()
        .expect("spawn plumbline");
    let status = loop {
        if let Some(s) = child.try_wait().expect("wait") {
            break Some(s);
        }
        if started.elapsed() > timeout {
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    let took = started.elapsed();
    let stderr =
        String::from_utf8_lossy(&std::fs::read(&err_path).unwrap_or_default()).into_owned();
    Ran {
        status,
        stderr,
        took,
    }
}

/// A broken promise: its kind (for telling distinct failures apart) and what happened.
struct Broken {
    key: String,
    what: String,
}

fn broken(key: impl Into<String>, what: impl Into<String>) -> Broken {
    Broken {
        key: key.into(),
        what: what.into(),
    }
}

/// Checks the exit status and stderr.
fn check_status(p: &Plan, t: &Template, ran: &Ran, out: &mut Vec<Broken>) {
    let Some(status) = ran.status else {
        out.push(broken(
            "hang",
            format!(
                "still running after {:.0} s; killed",
                ran.took.as_secs_f64()
            ),
        ));
        return;
    };
    let lines: Vec<&str> = ran
        .stderr
        .lines()
        .filter(|l| !l.trim().is_empty())
        .collect();
    let last = lines.last().copied().unwrap_or("");
    if let Some(sig) = status.signal() {
        // The line that says why (an allocation that failed, a panic), not the backtrace hint.
        let last = lines
            .iter()
            .find(|l| {
                l.contains("memory allocation") || l.contains("panicked") || l.starts_with("error")
            })
            .or(lines.first())
            .copied()
            .unwrap_or("");
        let name = match sig {
            6 => "SIGABRT",
            9 => "SIGKILL",
            11 => "SIGSEGV",
            _ => "signal",
        };
        out.push(broken(
            format!("killed by {name} {}", shape(last)),
            format!("killed by signal {sig} ({name}); stderr ends: {last}"),
        ));
        return;
    }
    let code = status.code().unwrap_or(-1);
    if let Some(l) = lines.iter().find(|l| l.contains("panicked")) {
        out.push(broken(
            format!("panic {}", shape(l)),
            format!("exit {code}: {l}"),
        ));
        return;
    }
    let baseline = p.changes.is_empty();
    let info = |l: &str| {
        l.starts_with("note: ")
            || (l.starts_with("plumbline: ") && l.ends_with("using the CPU backend"))
    };
    match code {
        0 => {
            if let Some((image, why)) = &p.must_fail {
                let ext = Path::new(image)
                    .extension()
                    .unwrap_or_default()
                    .to_string_lossy();
                out.push(broken(
                    format!("cut .{ext} image accepted"),
                    format!("exit 0 although {why}"),
                ));
            }
            if let Some(l) = lines.iter().find(|l| !info(l)) {
                out.push(broken(
                    format!("stderr on success {}", shape(l)),
                    format!("exit 0 with stderr line {l:?}"),
                ));
            }
        }
        1 => {
            let frames =
                t.subcommand == "correct" && p.groups.iter().any(|gr| gr.flag == "--readings");
            let stray: Vec<&str> = lines[..lines.len().saturating_sub(1)]
                .iter()
                .copied()
                .filter(|l| !(info(l) || frames && l.starts_with("error: ")))
                .collect();
            let last_ok = last
                .strip_prefix("error: ")
                .is_some_and(|m| !m.trim().is_empty());
            if !last_ok || !stray.is_empty() {
                out.push(broken(
                    format!(
                        "stderr not one line {}",
                        shape(stray.first().copied().unwrap_or(last))
                    ),
                    format!(
                        "exit 1 with {} stderr line(s): {:?}",
                        lines.len(),
                        ran.stderr
                    ),
                ));
            }
        }
        2 => {
            let clap = ran.stderr.starts_with("error: ")
                && (ran.stderr.contains("Usage: plumbline")
                    || ran.stderr.contains("For more information, try '--help'."));
            if !clap {
                out.push(broken(
                    "exit 2 not from clap",
                    format!("exit 2, stderr {:?}", ran.stderr),
                ));
            }
        }
        c => out.push(broken(format!("exit {c}"), format!("exit {c}: {last}"))),
    }
    if baseline && code != 0 {
        out.push(broken(
            "the valid command line failed",
            format!("exit {code}: {last}"),
        ));
    }
}

/// A path named on the command line, with the flag (or `positional`) that names it.
type Named = (String, String);

/// Flags whose value is a path the command reads.
const INPUT_FLAGS: &[&str] = &[
    "--camera",
    "--observations",
    "--readings",
    "--calib",
    "--input",
    "--homography",
    "--opencv",
    "--ros",
    "--kalibr",
    "--initial",
];
/// Flags whose value is a path the command writes.
const OUTPUT_FLAGS: &[&str] = &[
    "--output",
    "--observations-out",
    "--homography-out",
    "--overlay",
];
/// Flags without a value.
const SWITCHES: &[&str] = &["--fit", "--crop", "--no-robust", "--help", "--version"];

/// The paths a command line names as inputs and as outputs, each with its flag, split the way clap
/// splits it (near enough: only runs that get past clap can touch a file).
fn roles(args: &[String]) -> (Vec<Named>, Vec<Named>) {
    let (mut inputs, mut outputs) = (Vec::new(), Vec::new());
    let multi_images = args[0] != "simulate";
    let mut i = 1;
    while i < args.len() {
        let a = args[i].as_str();
        if a == "--" {
            inputs.extend(
                args[i + 1..]
                    .iter()
                    .map(|v| ("positional".to_string(), v.clone())),
            );
            break;
        }
        if SWITCHES.contains(&a) {
            i += 1;
        } else if a == "--images" && multi_images {
            i += 1;
            while i < args.len() && !args[i].starts_with("--") {
                inputs.push((a.to_string(), args[i].clone()));
                i += 1;
            }
        } else if a.starts_with("--") {
            if let Some(v) = args.get(i + 1) {
                if INPUT_FLAGS.contains(&a) {
                    inputs.push((a.to_string(), v.clone()));
                } else if OUTPUT_FLAGS.contains(&a) {
                    outputs.push((a.to_string(), v.clone()));
                }
            }
            i += 2;
        } else {
            inputs.push(("positional".to_string(), a.to_string()));
            i += 1;
        }
    }
    (inputs, outputs)
}

/// The entries of the run's folder (relative, as [`snapshot`] names them) that the run's inputs
/// name, directly or as the files of a folder they name, each with the flags that name it.
fn protected(dir: &Path, inputs: &[Named]) -> BTreeMap<String, Vec<String>> {
    let root = std::fs::canonicalize(dir).expect("run folder");
    let rel = |p: &Path| -> Option<String> {
        let c = std::fs::canonicalize(p).ok()?;
        let r = c.strip_prefix(&root).ok()?.to_string_lossy().into_owned();
        (!r.is_empty()).then_some(r)
    };
    let mut out: BTreeMap<String, Vec<String>> = BTreeMap::new();
    for (flag, value) in inputs {
        if value.is_empty() {
            continue;
        }
        let p = dir.join(value);
        let mut named: Vec<String> = rel(&p).into_iter().collect();
        if p.is_dir() {
            for e in std::fs::read_dir(&p).into_iter().flatten().flatten() {
                named.extend(rel(&e.path()));
            }
        }
        for n in named {
            let flags = out.entry(n).or_default();
            if !flags.contains(flag) {
                flags.push(flag.clone());
            }
        }
    }
    out
}

/// The output flags whose value names `path` or a folder above it.
fn written_by(outputs: &[Named], path: &str) -> String {
    let mut flags: Vec<&str> = outputs
        .iter()
        .filter(|(_, v)| {
            let v = v.trim_end_matches('/');
            let v = v.strip_prefix("./").unwrap_or(v);
            !v.is_empty() && (v == path || v == "." || path.starts_with(&format!("{v}/")))
        })
        .map(|(f, _)| f.as_str())
        .collect();
    flags.dedup();
    if flags.is_empty() {
        "no output flag".into()
    } else {
        flags.join(" and ")
    }
}

/// Checks the run's folder: inputs as they were, devices still devices, nothing removed, no
/// temporary files.
fn check_files(
    args: &[String],
    inputs: &BTreeMap<String, Vec<String>>,
    before: &BTreeMap<String, (char, u64)>,
    after: &BTreeMap<String, (char, u64)>,
    out: &mut Vec<Broken>,
) {
    let (_, outputs) = roles(args);
    let kind = |c: char| match c {
        'f' => "a file",
        'd' => "a folder",
        'l' => "a link",
        'c' => "a device",
        _ => "something else",
    };
    for (path, (k, h)) in before {
        let by = written_by(&outputs, path);
        let named = inputs.get(path).map(|f| f.join(" and "));
        match (after.get(path), named) {
            (None, _) => out.push(broken(
                format!("file removed (by {by})"),
                format!("{path} is gone (written by {by})"),
            )),
            (Some((k2, _)), _) if *k == 'c' && *k2 != 'c' => out.push(broken(
                format!("device replaced by {} (by {by})", kind(*k2)),
                format!(
                    "{path}, a device (like /dev/null), is now {} (written by {by})",
                    kind(*k2)
                ),
            )),
            (Some((k2, _)), Some(named)) if k2 != k => out.push(broken(
                format!(
                    "input replaced by {} (by {by}; input of {named})",
                    kind(*k2)
                ),
                format!(
                    "{path}, {} read through {named}, is now {} (written by {by})",
                    kind(*k),
                    kind(*k2)
                ),
            )),
            (Some((_, h2)), Some(named)) if h2 != h => out.push(broken(
                format!("input overwritten (by {by}; input of {named})"),
                format!("{path}, read through {named}, was overwritten (written by {by})"),
            )),
            _ => {}
        }
    }
    let debris: Vec<&String> = after.keys().filter(|k| k.contains(".tmp-")).collect();
    if !debris.is_empty() {
        out.push(broken(
            "temporary files left",
            format!("left behind: {debris:?}"),
        ));
    }
}

/// The distinct failures found so far: key -> (count, first run's report).
type Found = BTreeMap<String, (u64, String)>;

/// The shared files and settings of a campaign of runs.
struct Bench {
    all: Vec<Template>,
    work: TempDir,
    base: PathBuf,
    logs: PathBuf,
    corpus: Vec<Vec<u8>>,
    timeout: Duration,
}

impl Bench {
    fn new() -> Self {
        let all = templates();
        let work = TempDir::new("fuzz-cli");
        let base = work.join("base");
        build_base(&base);
        let logs = work.join("logs");
        std::fs::create_dir_all(&logs).expect("logs");
        let corpus = CORPUS
            .iter()
            .map(|n| std::fs::read(base.join(n)).expect("corpus"))
            .collect();
        let timeout =
            Duration::from_secs_f64(env_number("PLUMBLINE_FUZZ_TIMEOUT_S", DEFAULT_TIMEOUT_S));
        Bench {
            all,
            work,
            base,
            logs,
            corpus,
            timeout,
        }
    }

    /// Runs one plan in a fresh folder; returns its exit (for the histogram) and what it broke.
    fn run(&self, p: &Plan) -> (String, Duration, Vec<Broken>) {
        let dir = self.work.join("run");
        let _ = std::fs::remove_dir_all(&dir);
        materialize(p, &self.base, &dir);
        let args = p.args(&self.all);
        let inputs = protected(&dir, &roles(&args).0);
        let before = snapshot(&dir);
        let ran = execute(&args, &dir, &self.logs, self.timeout);
        let after = snapshot(&dir);
        let _ = std::fs::remove_dir_all(&dir);
        let code = match ran.status {
            None => "hang".to_string(),
            Some(s) => s
                .code()
                .map(|c| c.to_string())
                .unwrap_or_else(|| format!("signal {}", s.signal().unwrap_or(0))),
        };
        let mut out = Vec::new();
        check_status(p, &self.all[p.template], &ran, &mut out);
        check_files(&args, &inputs, &before, &after, &mut out);
        (code, ran.took, out)
    }

    /// Runs `cases` of `target` (built by `make`), prints the summary and the distinct failures,
    /// and fails the test if there are any.
    fn campaign(&self, target: &'static str, cases: Vec<u64>, make: impl Fn(u64) -> Plan) {
        let started = Instant::now();
        let mut codes: BTreeMap<String, u64> = BTreeMap::new();
        let mut found = Found::new();
        let mut failing_runs = 0;
        let mut slowest = (Duration::ZERO, 0);
        for &n in &cases {
            let p = make(n);
            let (code, took, out) = self.run(&p);
            *codes.entry(code).or_default() += 1;
            if took > slowest.0 {
                slowest = (took, n);
            }
            if !out.is_empty() {
                failing_runs += 1;
                record(target, &p, self, &out, &mut found);
            }
        }
        let histogram: Vec<String> = codes.iter().map(|(c, n)| format!("{c}: {n}")).collect();
        eprintln!(
            "fuzz {target}: seed {:#x}, {} runs in {:.1} s (slowest: case {} at {:.1} s); exit codes {{{}}}; {failing_runs} failing run(s), {} distinct failure(s)",
            seed(),
            cases.len(),
            started.elapsed().as_secs_f64(),
            slowest.1,
            slowest.0.as_secs_f64(),
            histogram.join(", "),
            found.len()
        );
        let mut text = String::new();
        for (key, (count, first)) in &found {
            let _ = write!(text, "\n- [{key}] x{count}: {first}");
        }
        if !found.is_empty() {
            eprintln!("fuzz {target}: distinct failures:{text}");
        }
        assert!(
            found.is_empty(),
            "fuzz {target}: {failing_runs} failing run(s), {} distinct failure(s):{text}",
            found.len()
        );
    }
}

/// Files whose bytes are spliced into mutated inputs.
const CORPUS: &[&str] = &[
    "camera.json",
    "obs.json",
    "calib.json",
    "readings.csv",
    "h.json",
    "left.yml",
    "small.pgm",
];

/// The cases to run: the one replayed, or `0..budget`.
fn cases(target: &str, budget: u64) -> Vec<u64> {
    match replay(target) {
        Some(Some(n)) => vec![n],
        Some(None) => Vec::new(),
        None => (0..budget).collect(),
    }
}

/// Random mutations of the valid command lines and of their files (the first runs: each command
/// line as it is).
#[test]
fn fuzz_the_command_line() {
    let bench = Bench::new();
    let runs = env_number("PLUMBLINE_FUZZ_RUNS", DEFAULT_RUNS) as u64;
    bench.campaign("cli", cases("cli", runs), |n| {
        plan(n, &bench.all, &bench.base, &bench.corpus)
    });
}

/// Every hostile value of every flag of every command line, alone, and every output flag aimed at
/// every input of its command line; a normal test run takes an even sample of
/// `PLUMBLINE_FUZZ_SWEEP_RUNS` (default 100) of them, `.ci/fuzz` all.
#[test]
fn sweep_hostile_values() {
    let bench = Bench::new();
    let all = sweep(&bench.all, &bench.base);
    let budget = env_number("PLUMBLINE_FUZZ_SWEEP_RUNS", DEFAULT_SWEEP_RUNS) as usize;
    let stride = all.len().div_ceil(budget.max(1)).max(1);
    let picked: Vec<u64> = (0..all.len() as u64).step_by(stride).collect();
    let chosen = match replay("sweep") {
        None => picked,
        Some(_) => cases("sweep", 0),
    };
    eprintln!(
        "fuzz sweep: {} single changes in all, running {} (budget {budget})",
        all.len(),
        chosen.len()
    );
    bench.campaign("sweep", chosen, |n| {
        let (template, group, value) = all[n as usize].clone();
        let mut groups = bench.all[template].groups.clone();
        let what = format!("{} value {value:?}", flag_name(&groups[group]));
        groups[group].values = vec![value];
        Plan {
            run: n,
            template,
            groups,
            changes: vec![what],
            files: Vec::new(),
            must_fail: None,
        }
    });
}

/// The sweep's single changes: (template, group, new value).
fn sweep(all: &[Template], base: &Path) -> Vec<(usize, usize, String)> {
    let mut out = Vec::new();
    for (ti, t) in all.iter().enumerate() {
        let inputs = input_files(&t.groups, base);
        for (gi, gr) in t.groups.iter().enumerate() {
            if gr.kind == Kind::Switch {
                continue;
            }
            let mut values = hostile(gr.kind);
            if matches!(gr.kind, Kind::Output | Kind::OutputDir) {
                values.extend(inputs.iter().cloned());
                values.extend(
                    t.groups
                        .iter()
                        .filter(|o| matches!(o.kind, Kind::InputDir))
                        .flat_map(|o| o.values.clone()),
                );
            }
            values.dedup();
            out.extend(values.into_iter().map(|v| (ti, gi, v)));
        }
    }
    out
}

/// Records a failing run under each of its broken promises; the first run of each is kept on disk.
fn record(target: &str, p: &Plan, bench: &Bench, out: &[Broken], found: &mut Found) {
    let (all, base) = (&bench.all, &bench.base);
    let t = &all[p.template];
    for b in out {
        let key = format!("{}: {}", t.name, b.key);
        if let Some(f) = found.get_mut(&key) {
            f.0 += 1;
            continue;
        }
        let keep = failures_dir().join(format!("{target}-{:x}-{}", seed(), p.run));
        if !keep.exists() {
            materialize(p, base, &keep);
            let _ = std::fs::write(keep.join("cmd.txt"), format!("{}\n", p.line(all)));
        }
        let changes = if p.changes.is_empty() {
            "unmutated".to_string()
        } else {
            p.changes.join("; ")
        };
        let first = format!(
            "{}\n    `{}` [{changes}] (PLUMBLINE_FUZZ_SEED={:#x} PLUMBLINE_FUZZ_CASE={target}:{}; inputs kept in {})",
            b.what,
            p.line(all),
            seed(),
            p.run,
            keep.display()
        );
        found.insert(key, (1, first));
    }
}
