//! Cost of render-and-compare verification (`query --verify N`) on one
//! category of 1,000 models on the default 324-view grid: the N best
//! candidates' stored silhouettes compared with a predicted one over every
//! azimuth of three elevation rings (108 views per candidate). The cost is
//! N × views popcount IoUs; it does not depend on the index's other rows.
//! Also the mask's refinement by the crop's colours, which a verified query runs once.

use criterion::{criterion_group, criterion_main, Criterion};
use viewdex::camera::grid::GridSpec;
use viewdex::index::{
    Dtype, EmbeddingId, Index, IndexParams, IndexWriter, Metric, ModelEntry, ModelHit,
};
use viewdex::rng::Rng;
use viewdex::silhouette;

const MODELS: usize = 1000;

fn rect(rng: &mut Rng) -> silhouette::Bits {
    let mut c = vec![0.0f32; 64 * 64];
    let (w, h) = (8 + rng.below(50) as usize, 8 + rng.below(50) as usize);
    for y in 0..h {
        for x in 0..w {
            c[y * 64 + x] = 1.0;
        }
    }
    silhouette::from_coverage(&c, 64, 64, 0.5).unwrap()
}

fn bench(c: &mut Criterion) {
    let t = tempfile::tempdir().unwrap();
    let grid = GridSpec::default();
    let nv = grid.len();
    let params = IndexParams {
        grid,
        render_size: 64,
        framing_margin: 0.1,
        embedding: EmbeddingId {
            name: "bench".into(),
            checksum: "none".into(),
        },
        dim: 8,
        dtype: Dtype::F32,
        metric: Metric::L2,
        source_frame: None,
        silhouette_side: Some(silhouette::SIDE as u32),
    };
    let models = (0..MODELS)
        .map(|i| ModelEntry {
            id: format!("m{i:05}"),
            category: "chair".into(),
            source_path: String::new(),
            box_dims: [1.0; 3],
            source_sum: None,
        })
        .collect();
    let mut w = IndexWriter::create(t.path(), params, models).unwrap();
    let mut rng = Rng::new(3);
    for row in w.pending_rows() {
        let sil: Vec<u8> = (0..nv)
            .flat_map(|_| silhouette::to_bytes(&rect(&mut rng)))
            .collect();
        w.put_views(row, &vec![row as f32; nv * 8], Some(&sil))
            .unwrap();
    }
    w.finish(None).unwrap();
    let index = Index::open(t.path()).unwrap();
    let mask = rect(&mut rng);
    let r = viewdex::camera::pascal::opencv_rotation(&viewdex::camera::Viewpoint {
        azimuth: 0.7,
        elevation: 0.3,
        theta: 0.0,
        distance: 3.0,
    });
    let grid = &index.manifest.params.grid;
    let near = viewdex::verify::neighbourhood(grid, &r, 180.0, 10.0);
    assert_eq!(near.len(), 108);
    let views = viewdex::verify::with_prior(grid, &r, &near, 0.0);
    for n in [10usize, 100, 1000] {
        let hits: Vec<ModelHit> = (0..n as u64)
            .map(|row| ModelHit {
                row,
                distance: 1.0 + row as f32,
                viewpoint: 0,
            })
            .collect();
        c.bench_function(&format!("verify {n} candidates x 108 views"), |b| {
            b.iter(|| viewdex::verify::verify(&index, &hits, &mask, &views, 0.1).unwrap())
        });
    }
}

/// The mask refined by the crop's colours (`query --mask-colour`, on by
/// default): a 64 px crop and its 32×32 logits, a disc of object colours on a
/// noisy background.
fn colour(c: &mut Criterion) {
    let side = 64usize;
    let mut rng = Rng::new(5);
    let mut data = vec![0u8; 3 * side * side];
    let mut logits = vec![0.0f32; 32 * 32];
    for y in 0..side {
        for x in 0..side {
            let d = ((x as f32 - 32.0).powi(2) + (y as f32 - 30.0).powi(2)).sqrt();
            let base = if d < 18.0 {
                [200u32, 60, 40]
            } else {
                [60, 120, 200]
            };
            for (k, b) in base.iter().enumerate() {
                data[3 * (y * side + x) + k] = (b + rng.below(40) as u32).min(255) as u8;
            }
            logits[(y / 2) * 32 + x / 2] = (18.0 - d) / 3.0;
        }
    }
    let crop = viewdex::render::RgbImage {
        width: side as u32,
        height: side as u32,
        data,
    };
    c.bench_function("mask colour refinement, 64 px crop", |b| {
        b.iter(|| viewdex::pose::mask::colour_refine(&crop, &logits, 32, 1.0).unwrap())
    });
}

criterion_group!(benches, bench, colour);
criterion_main!(benches);
