//! Writes the chessboard corners `calibrate-camera` finds, as JSON on stdout, so that another tool
//! can calibrate from exactly the same points (`benches/opencv_calibrate.py` feeds them to OpenCV's
//! `calibrateCamera` and `fisheye.calibrate`):
//!
//! ```sh
//! cargo run --release --example board_corners -- 9x6 0.025 assets/chessboard/left*.jpg > left.json
//! ```
//!
//! Output: `{"width", "height", "cols", "rows", "square_m", "views": [{"name", "board": [[x, y], ...]
//! (metres), "pixels": [[x, y], ...]}], "not_found": [...]}`; pixel centres at integers, as OpenCV's.
use std::path::PathBuf;

use plumbline::intrinsics::find_boards;
use serde_json::json;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [board, square, images @ ..] = args.as_slice() else {
        return Err("usage: board_corners COLSxROWS SQUARE_M IMAGE...".into());
    };
    let (cols, rows) = board.split_once('x').ok_or("board: COLSxROWS, e.g. 9x6")?;
    let (cols, rows): (usize, usize) = (cols.parse()?, rows.parse()?);
    let square: f64 = square.parse()?;
    let files: Vec<PathBuf> = images.iter().map(PathBuf::from).collect();
    let found = find_boards(&files, cols, rows, square)?;
    let pairs = |v: &[nalgebra::Vector2<f64>]| v.iter().map(|p| [p.x, p.y]).collect::<Vec<_>>();
    let out = json!({
        "width": found.size.0,
        "height": found.size.1,
        "cols": cols,
        "rows": rows,
        "square_m": square,
        "views": found.views.iter().map(|v| json!({
            "name": v.name,
            "board": pairs(&v.board),
            "pixels": pairs(&v.pixels),
        })).collect::<Vec<_>>(),
        "not_found": found.not_found,
    });
    println!("{}", serde_json::to_string(&out)?);
    Ok(())
}
