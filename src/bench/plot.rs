//! A self-written SVG plot of bench results: p50 latency against index size,
//! log-log, one line per method, with a legend. HNSW is drawn at its
//! operating point (fastest ef with recall@10 ≥ 0.95); the CSV has every ef.

use super::BenchRow;
use std::collections::BTreeMap;
use std::fmt::Write;

fn label(r: &BenchRow) -> String {
    match (r.method.as_str(), r.batch) {
        ("hnsw", _) => format!("{} hnsw {} ef={}", r.implementation, r.dtype, r.param),
        (m, 1) => format!("{} {m} {}", r.implementation, r.dtype),
        (m, b) => format!("{} {m} {} batch {b}", r.implementation, r.dtype),
    }
}

const COLORS: [&str; 12] = [
    "#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf",
    "#bcbd22", "#7f7f7f", "#393b79", "#637939",
];

/// Renders the plot.
pub fn svg(rows: &[BenchRow]) -> String {
    let series = collect_series(rows);
    let frame = Frame::around(&series);
    let mut s = String::new();
    frame.draw_axes(&mut s);
    for (i, (name, p)) in series.iter().enumerate() {
        frame.draw_series(&mut s, i, name, p);
    }
    s.push_str("</svg>\n");
    s
}

/// The plotted lines by legend name: (n, µs) points sorted by n, one per n.
fn collect_series(rows: &[BenchRow]) -> BTreeMap<String, Vec<(f64, f64)>> {
    let mut series: BTreeMap<String, Vec<(f64, f64)>> = BTreeMap::new();
    // HNSW: per implementation and size, the fastest ef reaching recall@10 ≥ 0.95.
    let mut hnsw: BTreeMap<(String, String, u64), f64> = BTreeMap::new();
    for r in rows {
        if r.method == "hnsw" && r.recall10 >= 0.95 && r.p50_us > 0.0 {
            let e = hnsw
                .entry((r.implementation.clone(), r.dtype.clone(), r.n))
                .or_insert(f64::MAX);
            *e = e.min(r.p50_us);
        }
    }
    for ((imp, dt, n), us) in hnsw {
        series
            .entry(format!("{imp} hnsw {dt} (fastest ef with R@10 ≥ 0.95)"))
            .or_default()
            .push((n as f64, us));
    }
    for r in rows {
        let quantised_batch = r.batch > 1 && r.dtype != "f32";
        if r.p50_us > 0.0 && r.n > 0 && r.method == "exact" && !quantised_batch {
            series
                .entry(label(r))
                .or_default()
                .push((r.n as f64, r.p50_us));
        }
        if r.implementation == "viewdex"
            && r.method == "exact"
            && r.batch == 1
            && r.bw_bound_us > 0.0
        {
            series
                .entry(format!("bandwidth bound {}", r.dtype))
                .or_default()
                .push((r.n as f64, r.bw_bound_us));
        }
    }
    for v in series.values_mut() {
        v.sort_by(|a, b| a.0.total_cmp(&b.0));
        v.dedup_by(|a, b| a.0 == b.0);
    }
    series
}

/// The picture's size, margins and log-log axis ranges (whole decades).
struct Frame {
    w: f64,
    h: f64,
    /// Left and top margins.
    ml: f64,
    mt: f64,
    /// Plot area width and height.
    pw: f64,
    ph: f64,
    /// Decades (log10) at the ends of the x and y axes.
    lx0: f64,
    lx1: f64,
    ly0: f64,
    ly1: f64,
}

impl Frame {
    /// The frame whose decades cover every point of `series`.
    fn around(series: &BTreeMap<String, Vec<(f64, f64)>>) -> Frame {
        let pts = series.values().flatten();
        let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for &(x, y) in pts {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
        if x0 > x1 {
            (x0, x1, y0, y1) = (1.0, 10.0, 1.0, 10.0);
        }
        let (lx0, lx1) = (
            x0.log10().floor(),
            x1.log10().ceil().max(x0.log10().floor() + 1.0),
        );
        let (ly0, ly1) = (
            y0.log10().floor(),
            y1.log10().ceil().max(y0.log10().floor() + 1.0),
        );
        let (w, h, ml, mr, mt, mb) = (980.0, 600.0, 80.0, 330.0, 40.0, 60.0);
        Frame {
            w,
            h,
            ml,
            mt,
            pw: w - ml - mr,
            ph: h - mt - mb,
            lx0,
            lx1,
            ly0,
            ly1,
        }
    }

    fn sx(&self, x: f64) -> f64 {
        self.ml + (x.log10() - self.lx0) / (self.lx1 - self.lx0) * self.pw
    }

    fn sy(&self, y: f64) -> f64 {
        self.mt + self.ph - (y.log10() - self.ly0) / (self.ly1 - self.ly0) * self.ph
    }

    /// The header, title, decade grid lines with their labels, the plot
    /// area's border and the axis titles.
    fn draw_axes(&self, s: &mut String) {
        let Frame {
            w,
            h,
            ml,
            mt,
            pw,
            ph,
            lx0,
            lx1,
            ly0,
            ly1,
        } = *self;
        let _ = writeln!(
            s,
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="12">"#
        );
        let _ = writeln!(s, r#"<rect width="100%" height="100%" fill="white"/>"#);
        let _ = writeln!(
            s,
            r#"<text x="{}" y="22" text-anchor="middle" font-size="15">Search latency (p50, one query at a time unless batched) vs index size</text>"#,
            ml + pw / 2.0
        );
        for d in lx0 as i32..=lx1 as i32 {
            let x = self.sx(10f64.powi(d));
            let _ = writeln!(
                s,
                r##"<line x1="{x}" y1="{mt}" x2="{x}" y2="{}" stroke="#ddd"/>"##,
                mt + ph
            );
            let _ = writeln!(
                s,
                r#"<text x="{x}" y="{}" text-anchor="middle">1e{d}</text>"#,
                mt + ph + 18.0
            );
        }
        for d in ly0 as i32..=ly1 as i32 {
            let y = self.sy(10f64.powi(d));
            let _ = writeln!(
                s,
                r##"<line x1="{ml}" y1="{y}" x2="{}" y2="{y}" stroke="#ddd"/>"##,
                ml + pw
            );
            let lab = match d {
                0 => "1 µs".to_string(),
                3 => "1 ms".to_string(),
                6 => "1 s".to_string(),
                _ => format!("1e{d} µs"),
            };
            let _ = writeln!(
                s,
                r#"<text x="{}" y="{}" text-anchor="end">{lab}</text>"#,
                ml - 6.0,
                y + 4.0
            );
        }
        let _ = writeln!(
            s,
            r#"<rect x="{ml}" y="{mt}" width="{pw}" height="{ph}" fill="none" stroke="black"/>"#
        );
        let _ = writeln!(
            s,
            r#"<text x="{}" y="{}" text-anchor="middle">models per shard (log)</text>"#,
            ml + pw / 2.0,
            h - 15.0
        );
        let _ = writeln!(
            s,
            r#"<text x="18" y="{}" text-anchor="middle" transform="rotate(-90 18 {})">latency per query (log)</text>"#,
            mt + ph / 2.0,
            mt + ph / 2.0
        );
    }

    /// Series `i`: its line, its points and its legend entry.
    fn draw_series(&self, s: &mut String, i: usize, name: &str, p: &[(f64, f64)]) {
        let c = COLORS[i % COLORS.len()];
        let dash = if name.starts_with("bandwidth") {
            "2,3"
        } else if name.starts_with("faiss") {
            "8,4"
        } else if name.starts_with("hnswlib") {
            "3,3,8,3"
        } else {
            "none"
        };
        let path: Vec<String> = p
            .iter()
            .map(|&(x, y)| format!("{:.1},{:.1}", self.sx(x), self.sy(y)))
            .collect();
        let _ = writeln!(
            s,
            r#"<polyline points="{}" fill="none" stroke="{c}" stroke-width="2" stroke-dasharray="{dash}"/>"#,
            path.join(" ")
        );
        for &(x, y) in p {
            let _ = writeln!(
                s,
                r#"<circle cx="{:.1}" cy="{:.1}" r="3" fill="{c}"/>"#,
                self.sx(x),
                self.sy(y)
            );
        }
        let ly = self.mt + 10.0 + i as f64 * 18.0;
        let lx = self.ml + self.pw + 15.0;
        let _ = writeln!(
            s,
            r#"<line x1="{lx}" y1="{ly}" x2="{}" y2="{ly}" stroke="{c}" stroke-width="2" stroke-dasharray="{dash}"/>"#,
            lx + 30.0
        );
        let _ = writeln!(
            s,
            r#"<text x="{}" y="{}">{}</text>"#,
            lx + 36.0,
            ly + 4.0,
            xml_escape(name)
        );
    }
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}
