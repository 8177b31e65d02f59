//! `viewdex scan`: find, load and report every model of a collection before
//! a long build. Formatting only; the work is `viewdex::dataset::scan`.

use std::io::IsTerminal;
use std::path::PathBuf;

use anyhow::{Context, Result};
use viewdex::dataset::{self, DiscoverOptions, ModelReport, ModelStatus, ScanOptions, ScanReport};
use viewdex::mesh::{Axes, Axis, LoadOptions};

/// Flags of `viewdex scan`.
#[derive(clap::Args, Debug)]
#[command(
    after_help = "Layouts are detected: ShapeNetCore v2 (<synset>/<id>/models/model_normalized.obj), \
v1 (<synset>/<id>/model.obj), or any folder tree of .obj/.gltf/.glb files (id = relative path \
without extension, category = top folder).\n\nExit status: 0 when the scan ran (even if models \
are bad), 2 when the dataset cannot be read."
)]
pub struct Args {
    /// The collection's root folder.
    pub dataset: PathBuf,
    /// Print one JSON document (models array + summary) instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Keep only these categories: names (chair,car) or synset ids, comma-separated.
    #[arg(long, value_delimiter = ',')]
    pub categories: Vec<String>,
    /// A ShapeNet taxonomy.json naming extra synsets [default: DATASET/taxonomy.json if present].
    #[arg(long, value_name = "FILE")]
    pub taxonomy: Option<PathBuf>,
    /// The source files' up axis: +x -x +y -y +z -z.
    #[arg(
        long,
        value_name = "AXIS",
        default_value = "+y",
        allow_hyphen_values = true
    )]
    pub up: String,
    /// The source files' front axis (the direction the object faces).
    #[arg(
        long,
        value_name = "AXIS",
        default_value = "-z",
        allow_hyphen_values = true
    )]
    pub front: String,
    /// Refuse model files larger than this many MiB.
    #[arg(long, value_name = "N", default_value_t = 512)]
    pub max_file_mb: u64,
    /// Worker threads (0 = one per core).
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub threads: usize,
    /// Decode every texture (slower) instead of only checking that it exists.
    #[arg(long)]
    pub check_textures: bool,
    /// List every model in the table, not only the failed ones.
    #[arg(long, short)]
    pub verbose: bool,
}

pub fn run(a: Args) -> Result<i32> {
    let up: Axis = a.up.parse().context("--up")?;
    let front: Axis = a.front.parse().context("--front")?;
    let axes = Axes::new(up, front).context("--up/--front")?;
    let load = LoadOptions {
        axes,
        max_file_bytes: a.max_file_mb.saturating_mul(1 << 20),
        load_textures: a.check_textures,
        root: Some(a.dataset.clone()),
        ..LoadOptions::default()
    };
    let dopts = DiscoverOptions {
        taxonomy: a.taxonomy.clone(),
        categories: a.categories.clone(),
    };
    let found = dataset::discover(&a.dataset, &dopts)
        .with_context(|| format!("scanning {}", a.dataset.display()))?;
    if !a.categories.is_empty() && found.models.is_empty() {
        anyhow::bail!(
            "no models in {} match --categories {} (names like chair, car, aeroplane, or synset ids)",
            a.dataset.display(),
            a.categories.join(",")
        );
    }
    let opts = ScanOptions {
        load,
        threads: a.threads,
    };
    let bar = if !a.json && std::io::stderr().is_terminal() {
        let b = indicatif::ProgressBar::new(found.models.len() as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{bar:40} {pos}/{len} models {per_sec} eta {eta}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        Some(b)
    } else {
        None
    };
    let report = dataset::scan_discovered(&found, &opts, &|_| {
        if let Some(b) = &bar {
            b.inc(1);
        }
    });
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", human(&report, a.verbose));
    }
    Ok(0)
}

fn dims(d: Option<[f32; 3]>) -> String {
    d.map(|d| format!("{:.3}x{:.3}x{:.3}", d[0], d[1], d[2]))
        .unwrap_or_else(|| "-".into())
}

fn problems(m: &ModelReport) -> String {
    m.problems
        .iter()
        .map(|p| format!("{}: {}", p.kind, p.message))
        .collect::<Vec<_>>()
        .join("; ")
}

/// Aligned table (failed models always, the rest with `verbose`) + summary.
fn human(r: &ScanReport, verbose: bool) -> String {
    use std::fmt::Write;
    let mut out = String::new();
    let rows: Vec<&ModelReport> = r
        .models
        .iter()
        .filter(|m| verbose || m.status == ModelStatus::Failed)
        .collect();
    let _ = writeln!(
        out,
        "{} models in {} ({} layout)",
        r.models.len(),
        r.root.display(),
        r.layout.as_str()
    );
    if !rows.is_empty() {
        let cells: Vec<[String; 9]> = rows
            .iter()
            .map(|m| {
                [
                    m.status.as_str().to_string(),
                    if m.category.is_empty() {
                        "-".into()
                    } else {
                        m.category.clone()
                    },
                    m.id.clone(),
                    m.vertices.to_string(),
                    m.triangles.to_string(),
                    dims(m.dims),
                    m.materials.len().to_string(),
                    format!("{}/{}", m.textures_found, m.textures_missing),
                    problems(m),
                ]
            })
            .collect();
        let head = [
            "STATUS",
            "CATEGORY",
            "ID",
            "VERTS",
            "TRIS",
            "DIMS",
            "MATS",
            "TEX ok/miss",
            "PROBLEMS",
        ];
        let mut w = head.map(str::len);
        for c in &cells {
            for k in 0..8 {
                w[k] = w[k].max(c[k].chars().count());
            }
        }
        let line = |cols: [&str; 9]| {
            let mut s = String::new();
            for k in 0..9 {
                let right = matches!(k, 3 | 4 | 6);
                let cell = if k == 8 {
                    cols[k].to_string()
                } else if right {
                    format!("{:>1$}", cols[k], w[k])
                } else {
                    format!("{:<1$}", cols[k], w[k])
                };
                s.push_str(&cell);
                if k < 8 {
                    s.push_str("  ");
                }
            }
            s.trim_end().to_string()
        };
        let _ = writeln!(out, "{}", line(head));
        for c in &cells {
            let _ = writeln!(out, "{}", line(std::array::from_fn(|k| c[k].as_str())));
        }
        out.push('\n');
    } else if !verbose && !r.models.is_empty() {
        let _ = writeln!(out, "no failed models (--verbose lists them all)");
    }
    let s = &r.summary;
    let cw = s
        .per_category
        .keys()
        .map(|k| k.len().max(1))
        .chain([8])
        .max()
        .unwrap_or(8);
    let _ = writeln!(
        out,
        "{:<cw$}  {:>7}  {:>8}  {:>7}  {:>7}",
        "CATEGORY", "OK", "WARNINGS", "FAILED", "TOTAL"
    );
    for (cat, c) in &s.per_category {
        let name = if cat.is_empty() { "-" } else { cat };
        let _ = writeln!(
            out,
            "{name:<cw$}  {:>7}  {:>8}  {:>7}  {:>7}",
            c.ok,
            c.warnings,
            c.failed,
            c.total()
        );
    }
    let t = &s.totals;
    let _ = writeln!(
        out,
        "{:<cw$}  {:>7}  {:>8}  {:>7}  {:>7}",
        "all",
        t.ok,
        t.warnings,
        t.failed,
        t.total()
    );
    if !s.problems_by_kind.is_empty() {
        let _ = writeln!(out, "\nmodels with each problem kind:");
        for (k, n) in &s.problems_by_kind {
            let _ = writeln!(out, "  {k:<30} {n:>7}");
        }
    }
    let _ = writeln!(
        out,
        "\n{} models, {:.1} MB, {} triangles in {:.2} s on {} threads: {:.1} models/s, {:.1} MB/s",
        s.models,
        s.total_bytes as f64 / 1e6,
        s.total_triangles,
        s.seconds,
        s.threads,
        s.models_per_s,
        s.mb_per_s
    );
    out
}
