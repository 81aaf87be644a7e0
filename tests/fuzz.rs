//! Fuzzing at a fixed budget (issue 11): a seeded, mutation-based fuzzer per file parser of the
//! library (`fuzz::parsers`) and a fuzzer of the `plumbline` binary that mutates valid command lines
//! and their input files (`fuzz::cli`).
//!
//! Budgets come from the environment, so a normal test run stays short and CI can raise them
//! (`.ci/fuzz`):
//!
//! - `PLUMBLINE_FUZZ_SECONDS`: seconds shared by the parser fuzzers (default 20, split by weight);
//! - `PLUMBLINE_FUZZ_RUNS`: runs of the binary with random mutations (default 250);
//! - `PLUMBLINE_FUZZ_SWEEP_RUNS`: runs of the sweep of single hostile values (default 100, an even
//!   sample of about 1300; `.ci/fuzz` runs them all);
//! - `PLUMBLINE_FUZZ_SEED`: the seed (decimal or `0x` hex; default [`DEFAULT_SEED`]);
//! - `PLUMBLINE_FUZZ_CASE=TARGET:N`: replays case `N` of one target only (`camera:1234`, `cli:17`,
//!   `sweep:862`), as printed with every failure;
//! - `PLUMBLINE_FUZZ_TIMEOUT_S`: seconds after which one run of the binary is a hang (default 20).
//!
//! Every case is drawn from its own generator, seeded by the seed, the target and the case number,
//! so a case printed with a failure replays alone whatever the budget. Failing inputs are kept under
//! `$TMPDIR/plumbline-fuzz-failures/`.

mod cli;
mod parsers;

use std::path::PathBuf;

use plumbline::synth::Rng;

/// The seed when `PLUMBLINE_FUZZ_SEED` is not set: the number, so runs are reproducible.
pub const DEFAULT_SEED: u64 = 0x11;

/// The fuzzing seed.
pub fn seed() -> u64 {
    let Ok(text) = std::env::var("PLUMBLINE_FUZZ_SEED") else {
        return DEFAULT_SEED;
    };
    let t = text.trim();
    let parsed = match t.strip_prefix("0x") {
        Some(hex) => u64::from_str_radix(hex, 16),
        None => t.parse(),
    };
    parsed.unwrap_or_else(|_| panic!("PLUMBLINE_FUZZ_SEED={text:?} is not a number"))
}

/// A number from the environment, or `default`.
pub fn env_number(name: &str, default: f64) -> f64 {
    match std::env::var(name) {
        Ok(v) => v
            .trim()
            .parse()
            .unwrap_or_else(|_| panic!("{name}={v:?} is not a number")),
        Err(_) => default,
    }
}

/// The one case to replay for `target`, if `PLUMBLINE_FUZZ_CASE` names one: `Some(None)` when
/// another target's case is replayed (run nothing), `None` when no case is named (run the budget).
pub fn replay(target: &str) -> Option<Option<u64>> {
    let text = std::env::var("PLUMBLINE_FUZZ_CASE").ok()?;
    let (t, n) = text
        .rsplit_once(':')
        .unwrap_or_else(|| panic!("PLUMBLINE_FUZZ_CASE={text:?}: expected TARGET:N"));
    let n: u64 = n
        .parse()
        .unwrap_or_else(|_| panic!("PLUMBLINE_FUZZ_CASE={text:?}: N is not a number"));
    Some((t == target).then_some(n))
}

/// The generator of case `n` of `target`.
pub fn case_rng(seed: u64, target: &str, n: u64) -> Rng {
    // FNV-1a of the target's name keeps the targets' streams apart.
    let name = target.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    });
    Rng::new(seed ^ name ^ n.wrapping_mul(0xD1B5_4A32_D192_ED03))
}

/// The folder where failing inputs are kept.
pub fn failures_dir() -> PathBuf {
    let d = std::env::temp_dir().join("plumbline-fuzz-failures");
    let _ = std::fs::create_dir_all(&d);
    d
}

/// A whole number below `n` (`n` > 0).
pub fn below(rng: &mut Rng, n: usize) -> usize {
    (rng.next_u64() % n.max(1) as u64) as usize
}

/// True with probability `p`.
pub fn chance(rng: &mut Rng, p: f64) -> bool {
    rng.uniform() < p
}

/// One of `items` (not empty).
pub fn pick<'a, T>(rng: &mut Rng, items: &'a [T]) -> &'a T {
    &items[below(rng, items.len())]
}

/// Numbers and words a number in a text file is replaced with.
pub const HOSTILE_NUMBERS: &[&str] = &[
    "NaN",
    "nan",
    "inf",
    "-inf",
    "Infinity",
    "1e308",
    "1e309",
    "-1e309",
    "-0",
    "0",
    "-1",
    "1e-320",
    "5e-324",
    "4294967296",
    "4294967297",
    "-2147483649",
    "18446744073709551616",
    "99999999999999999999999999",
    "9007199254740993",
    "65536",
    "0x10",
    "1_000",
    "1.5",
    "\"1\"",
    "\"NaN\"",
    "null",
    "true",
    "[]",
    "{}",
    "\"\"",
];

/// Characters and short strings that mean something to the parsers.
const INTERESTING_TEXT: &[&str] = &[
    "\"", "{", "}", "[", "]", ",", ":", "\n", "\r\n", "\0", "\u{feff}", "−", "°", "'", "″", "#",
    "e", "E", "-", ".", "\\", "\\u0000", "\\ud800", " ", "\t", "x", "/", "*", "ü", "%YAML",
];

/// Integers written over binary headers (image sizes, offsets, counts).
const INTERESTING_INTS: &[u32] = &[
    0,
    1,
    2,
    0x7f,
    0x80,
    0xff,
    0x100,
    0x7fff,
    0x8000,
    0xffff,
    0x1_0000,
    0x7fff_ffff,
    0x8000_0000,
    0xffff_ffff,
];

/// The byte ranges of the number tokens of a text.
fn number_tokens(data: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < data.len() {
        let starts = data[i].is_ascii_digit()
            || (matches!(data[i], b'-' | b'.')
                && data.get(i + 1).is_some_and(|c| c.is_ascii_digit()));
        if !starts {
            i += 1;
            continue;
        }
        let s = i;
        i += 1;
        while i < data.len() && (data[i].is_ascii_digit() || b".eE+-".contains(&data[i])) {
            i += 1;
        }
        out.push((s, i));
    }
    out
}

/// The byte ranges of the lines of a text, each with its newline.
fn line_ranges(data: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut s = 0;
    for (i, &b) in data.iter().enumerate() {
        if b == b'\n' {
            out.push((s, i + 1));
            s = i + 1;
        }
    }
    if s < data.len() {
        out.push((s, data.len()));
    }
    out
}

/// A position in `data`, biased towards its first 64 bytes (headers) for binary data.
fn position(rng: &mut Rng, len: usize, text: bool) -> usize {
    if !text && len > 64 && chance(rng, 0.6) {
        below(rng, 64)
    } else {
        below(rng, len)
    }
}

/// Applies one mutation to `data`; `corpus` gives material to splice from; `text` picks the
/// text-aware mutations (numbers, lines). Returns the mutation's name.
pub fn mutate(rng: &mut Rng, data: &mut Vec<u8>, corpus: &[Vec<u8>], text: bool) -> &'static str {
    if data.is_empty() {
        data.extend_from_slice(pick(rng, INTERESTING_TEXT).as_bytes());
        return "insert";
    }
    let len = data.len();
    let at = position(rng, len, text);
    match below(rng, 10) {
        0 => {
            data[at] ^= 1 << below(rng, 8);
            "flip"
        }
        1 => {
            let random = rng.next_u64() as u8;
            data[at] = if text {
                pick(rng, INTERESTING_TEXT).as_bytes()[0]
            } else {
                *pick(rng, &[0u8, 1, 0x7f, 0x80, 0xfe, 0xff, random])
            };
            "byte"
        }
        2 => {
            let bytes: Vec<u8> = if text {
                pick(rng, INTERESTING_TEXT).as_bytes().to_vec()
            } else {
                (0..1 + below(rng, 8))
                    .map(|_| rng.next_u64() as u8)
                    .collect()
            };
            data.splice(at..at, bytes);
            "insert"
        }
        3 => {
            let n = 1 + below(rng, 16.min(len - at));
            data.drain(at..at + n);
            "delete"
        }
        4 => {
            let n = 1 + below(rng, 64.min(len - at));
            let chunk = data[at..at + n].to_vec();
            let to = below(rng, len + 1);
            data.splice(to..to, chunk);
            "duplicate"
        }
        5 if text => mutate_lines(rng, data),
        6 if text => mutate_number(rng, data),
        5 | 6 => {
            let v = *pick(rng, INTERESTING_INTS);
            let bytes = match below(rng, 4) {
                0 => (v as u16).to_be_bytes().to_vec(),
                1 => (v as u16).to_le_bytes().to_vec(),
                2 => v.to_be_bytes().to_vec(),
                _ => v.to_le_bytes().to_vec(),
            };
            let end = (at + bytes.len()).min(len);
            data.splice(at..end, bytes);
            "integer"
        }
        7 => {
            data.truncate(below(rng, len));
            "truncate"
        }
        8 => {
            let other = pick(rng, corpus);
            if other.is_empty() {
                return "splice";
            }
            let from = below(rng, other.len());
            let n = 1 + below(rng, 128.min(other.len() - from));
            let end = (at + 1 + below(rng, 32)).min(len);
            data.splice(at..end, other[from..from + n].iter().copied());
            "splice"
        }
        _ => {
            // A run of the same byte, as a corrupted sector or a zero-filled tail gives.
            let n = 1 + below(rng, 256);
            let b = *pick(rng, &[0u8, 0xff, b'9', b' ']);
            let end = (at + n).min(len);
            data.splice(at..end, std::iter::repeat_n(b, n));
            "fill"
        }
    }
}

/// Duplicates, deletes or swaps whole lines.
fn mutate_lines(rng: &mut Rng, data: &mut Vec<u8>) -> &'static str {
    let lines = line_ranges(data);
    let (s, e) = *pick(rng, &lines);
    match below(rng, 3) {
        0 => {
            let line = data[s..e].to_vec();
            data.splice(e..e, line);
            "duplicate-line"
        }
        1 => {
            data.drain(s..e);
            "delete-line"
        }
        _ => {
            let (s2, e2) = *pick(rng, &lines);
            let (a, b) = if s <= s2 {
                ((s, e), (s2, e2))
            } else {
                ((s2, e2), (s, e))
            };
            if a.1 > b.0 {
                return "swap-lines";
            }
            let (first, second) = (data[a.0..a.1].to_vec(), data[b.0..b.1].to_vec());
            data.splice(b.0..b.1, first);
            data.splice(a.0..a.1, second);
            "swap-lines"
        }
    }
}

/// Replaces one number of a text with a hostile one.
fn mutate_number(rng: &mut Rng, data: &mut Vec<u8>) -> &'static str {
    let tokens = number_tokens(data);
    if tokens.is_empty() {
        return "number";
    }
    let (s, e) = *pick(rng, &tokens);
    data.splice(s..e, pick(rng, HOSTILE_NUMBERS).bytes());
    "number"
}

/// A panic's message.
pub fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "(a panic with a non-text payload)".into())
}

/// Bytes shown in a message: escaped, at most `max` of them.
pub fn excerpt(data: &[u8], max: usize) -> String {
    let shown: String = data[..data.len().min(max)].escape_ascii().to_string();
    if data.len() > max {
        format!("{shown}... ({} bytes)", data.len())
    } else {
        shown
    }
}

/// A message reduced to its shape, to tell failures apart: digits dropped, at most 80 chars.
pub fn shape(message: &str) -> String {
    message
        .chars()
        .filter(|c| !c.is_ascii_digit())
        .take(80)
        .collect()
}

#[test]
fn the_mutators_stay_in_bounds_and_find_numbers() {
    assert_eq!(
        number_tokens(b"[1, -2.5e3, x9, .5]"),
        vec![(1, 2), (4, 10), (13, 14), (16, 18)]
    );
    assert_eq!(
        line_ranges(b"a\nbc\n\nd"),
        vec![(0, 2), (2, 5), (5, 6), (6, 7)]
    );
    let corpus = vec![b"{\"a\": [1, 2]}\n{\"b\": 3}\n".to_vec(), vec![0u8; 100]];
    let mut rng = Rng::new(1);
    for i in 0..20_000 {
        let mut d = corpus[i % 2].clone();
        for _ in 0..4 {
            mutate(&mut rng, &mut d, &corpus, i % 2 == 0);
        }
    }
}
