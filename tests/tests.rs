//! The integration tests, in one test binary (one link, one run, tests from every module in
//! parallel). Each module covers one area; `util` holds what they share: temporary folders, the
//! GPU, and `Cmd`, the builder for runs of the `plumbline` binary.
//!
//! `alloc` installs the binary's global allocator (it counts on its own threads only, see there).

#![allow(
    unreachable_pub,
    reason = "the modules of this one test binary share `util`'s helpers, which are `pub` to them"
)]

mod house;
mod util;

mod alloc;
mod cli;
mod correct_cli;
mod detect;
mod detect_cli;
mod embedding;
mod experiments;
mod fuzz;
mod images;
mod import;
mod intrinsics;
mod metadata;
mod parsers;
mod readings;
mod safety;
mod solver;
mod stream;
mod warp;
mod watch;
