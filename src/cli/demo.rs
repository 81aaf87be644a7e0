//! `plumbline demo`: the main job end to end on the project's assets (no arguments needed).

use std::io::Write;
use std::path::PathBuf;

use anyhow::Result;

/// Run the main job end to end on the project's rendered street views with known truth.
#[derive(clap::Args, Debug)]
pub(crate) struct Args {
    /// Folder for the demo's files: new, empty, or an earlier demo's (its report.json says so);
    /// a folder holding other files is refused. The scene is read from the checkout's
    /// assets/scene, or from the folder PLUMBLINE_ASSETS names.
    #[arg(long, value_name = "DIR", default_value = "plumbline-demo")]
    output: PathBuf,
}

/// Runs `demo`.
pub(crate) fn run(a: Args, out: &mut dyn Write) -> Result<()> {
    let assets = plumbline::demo::assets_dir();
    super::guard(&[Some(&assets)], &[], &[Some(&a.output)])?;
    let report = plumbline::demo::run_demo(&a.output)?;
    write!(out, "{}", report.text)?;
    Ok(())
}
