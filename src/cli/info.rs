//! `viewdex info INDEX [--json]`: the manifest and sizes of an index.

use anyhow::{Context, Result};
use std::path::PathBuf;
use viewdex::index::Index;

/// Flags of `viewdex info`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Index directory.
    pub index: PathBuf,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

fn mib(b: u64) -> String {
    format!("{:.2} MiB", b as f64 / (1024.0 * 1024.0))
}

pub fn run(a: Args) -> Result<i32> {
    let idx =
        Index::open(&a.index).with_context(|| format!("opening index {}", a.index.display()))?;
    let i = idx.info();
    if a.json {
        println!("{}", serde_json::to_string_pretty(&i)?);
        return Ok(0);
    }
    let m = &i.manifest;
    let p = &m.params;
    let g = &p.grid;
    println!("index          {}", i.dir);
    println!("format         version {}", m.format_version);
    println!(
        "models         {} ({} skipped{})",
        i.n_models,
        m.skipped.len(),
        if i.n_deleted > 0 {
            format!(", {} replaced and not searched", i.n_deleted)
        } else {
            String::new()
        }
    );
    if i.segments.len() > 1 {
        println!("segments       {}", i.segments.len());
        for s in &i.segments {
            println!(
                "  {:<20} {} models{} ({})",
                s.dir,
                s.n_models,
                if s.n_deleted > 0 {
                    format!(", {} deleted", s.n_deleted)
                } else {
                    String::new()
                },
                mib(s.bytes)
            );
        }
    }
    println!(
        "viewpoints     {} (azimuth step {}°, elevation {}..{}° step {}°, theta {}..{}° step {}°, distance {})",
        m.n_viewpoints,
        g.azimuth_step,
        g.elevation_min,
        g.elevation_max,
        g.elevation_step,
        g.theta_min,
        g.theta_max,
        g.theta_step,
        g.distance
    );
    println!(
        "descriptors    dim {}, {}, {:?}",
        p.dim,
        p.dtype.name(),
        p.metric
    );
    println!(
        "render         {} px, framing margin {}",
        p.render_size, p.framing_margin
    );
    println!(
        "embedding      {} (checksum {})",
        p.embedding.name, p.embedding.checksum
    );
    match &m.hnsw {
        Some(h) => println!(
            "hnsw           m {}, ef_construction {}, seed {}",
            h.m, h.ef_construction, h.seed
        ),
        None => println!("hnsw           none (exact search only)"),
    }
    if i.has_silhouettes {
        println!(
            "silhouettes    {0}×{0} bits per view (128 B): query --verify / --refine work",
            p.silhouette_side.unwrap_or(32)
        );
    } else {
        println!(
            "silhouettes    none (built before them or with --no-silhouettes): no --verify / --refine"
        );
    }
    if !i.has_source_sums {
        println!("sources        no source sums (built before they were recorded): build-index --add cannot tell changed models");
    }
    println!("categories     {}", i.categories.len());
    for c in &i.categories {
        println!(
            "  {:<20} rows {}..{} ({})",
            c.name,
            c.start,
            c.end,
            c.end - c.start
        );
    }
    println!(
        "size           {} total: matrices {}, graphs {}, silhouettes {}, model table {} ({:.1} B per model-viewpoint)",
        mib(i.bytes_total),
        mib(i.bytes_matrices),
        mib(i.bytes_graphs),
        mib(i.bytes_silhouettes),
        mib(i.bytes_models),
        i.bytes_per_model_per_viewpoint
    );
    Ok(0)
}
