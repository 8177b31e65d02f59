//! `viewdex gen-models`: writes a procedural ShapeNetCore v2 collection.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use viewdex::procgen::{self, Category};

/// Flags of `viewdex gen-models`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Output folder (the collection root; created if missing).
    pub out: PathBuf,
    /// Models per category.
    #[arg(long, default_value_t = 6)]
    pub per_category: u64,
    /// Seed: the same seed writes byte-identical files.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Comma-separated Pascal3D+ names or synset ids (default: all 12).
    #[arg(long, value_delimiter = ',')]
    pub categories: Vec<String>,
    /// Comma-separated sub-types to keep (e.g. glider,flyingwing,galley; the
    /// variant= of each OBJ's header): each category writes the first
    /// --per-category models of those, a subset of the unfiltered collection.
    #[arg(long, value_delimiter = ',')]
    pub variants: Vec<String>,
    /// Version of the generator: 1 is the one the shipped networks were
    /// trained on (no sailplanes, flying wings or galleys); 2 adds them.
    #[arg(long, default_value_t = procgen::GENERATOR,
          value_parser = clap::value_parser!(u32).range(1..=procgen::GENERATOR as i64))]
    pub generator: u32,
    /// Write into a non-empty folder (models already there that this run
    /// does not write are left as they are).
    #[arg(long)]
    pub force: bool,
}

pub fn run(args: Args) -> Result<i32> {
    let mut cats = Vec::new();
    for name in &args.categories {
        match Category::parse(name) {
            Some(c) if !cats.contains(&c) => cats.push(c),
            Some(_) => {}
            None => bail!(
                "unknown category {name:?}; expected one of: {}",
                Category::ALL.map(|c| c.name()).join(", ")
            ),
        }
    }
    if cats.is_empty() {
        cats = Category::ALL.to_vec();
    }
    let non_empty = std::fs::read_dir(&args.out).is_ok_and(|mut d| d.next().is_some());
    if non_empty && !args.force {
        bail!(
            "{} is not empty: old models would mix with the new collection (use another folder, or --force)",
            args.out.display()
        );
    }
    let spec = procgen::CollectionSpec {
        per_category: args.per_category,
        seed: args.seed,
        variants: &args.variants,
        generator: args.generator,
    };
    let written = procgen::write_collection_of(&args.out, &cats, &spec)
        .with_context(|| format!("writing models to {}", args.out.display()))?;
    let tris: usize = written.iter().map(|w| w.triangles).sum();
    let bytes: u64 = written.iter().map(|w| w.bytes).sum();
    for c in &cats {
        let mine: Vec<_> = written.iter().filter(|w| w.category == *c).collect();
        let t: usize = mine.iter().map(|w| w.triangles).sum();
        println!(
            "{:<12} {} {:>3} models {:>8} triangles (mean {})",
            c.name(),
            c.synset(),
            mine.len(),
            t,
            t / mine.len().max(1)
        );
    }
    println!(
        "wrote {} models, {} triangles, {:.2} MB to {}",
        written.len(),
        tris,
        bytes as f64 / 1e6,
        args.out.display()
    );
    Ok(0)
}
