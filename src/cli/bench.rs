//! `viewdex bench` (not built yet).

use anyhow::{bail, Result};

/// Flags of `viewdex bench`.
#[derive(clap::Args, Debug)]
pub struct Args {}

pub fn run(_args: Args) -> Result<i32> {
    bail!("`viewdex bench` is not built yet")
}
