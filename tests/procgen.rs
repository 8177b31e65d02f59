//! Procedural fixture models: determinism, closed outward parts, loading
//! through `viewdex::mesh::load`, category conventions, variation, CLI.

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::{Path, PathBuf};

use viewdex::mesh::{axes, load, Axes, LoadOptions, Mesh};
use viewdex::procgen::{self, generate, mesh_with_triangles, Category, GeneratedModel};

use crate::support::run as viewdex;

/// Each directed edge exactly once and its reverse exactly once.
fn closed_and_consistent(tris: &[[u32; 3]]) -> bool {
    let mut e: HashMap<(u32, u32), u32> = HashMap::new();
    for t in tris {
        for k in 0..3 {
            *e.entry((t[k], t[(k + 1) % 3])).or_default() += 1;
        }
    }
    e.iter()
        .all(|(&(a, b), &c)| c == 1 && e.get(&(b, a)) == Some(&1))
}

fn signed_volume(pos: &[[f32; 3]], tris: &[[u32; 3]]) -> f64 {
    tris.iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| pos[i as usize].map(|x| x as f64));
            (a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0])
                + a[2] * (b[0] * c[1] - b[1] * c[0]))
                / 6.0
        })
        .sum()
}

fn area(pos: &[[f32; 3]], t: &[u32; 3]) -> f64 {
    let [a, b, c] = t.map(|i| pos[i as usize].map(|x| x as f64));
    let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let v = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
    let n = [
        u[1] * v[2] - u[2] * v[1],
        u[2] * v[0] - u[0] * v[2],
        u[0] * v[1] - u[1] * v[0],
    ];
    0.5 * (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt()
}

/// The model moved into the canonical frame and normalised, as the loader
/// does, computed here independently of `GeneratedModel::canonical_mesh`.
fn canonical(m: &GeneratedModel) -> Mesh {
    let mut mesh = m.mesh.clone();
    Axes::SHAPENET.to_canonical(&mut mesh);
    axes::normalise(&mut mesh);
    assert_eq!(mesh, m.canonical_mesh());
    mesh
}

fn part_centroid(m: &GeneratedModel, mesh: &Mesh, prefix: &str) -> Option<[f64; 3]> {
    let mut c = [0.0; 3];
    let mut n = 0usize;
    for p in m.parts.iter().filter(|p| p.name.starts_with(prefix)) {
        for v in &mesh.positions[p.first_vertex..p.first_vertex + p.vertex_count] {
            for k in 0..3 {
                c[k] += v[k] as f64;
            }
            n += 1;
        }
    }
    (n > 0).then(|| c.map(|x| x / n as f64))
}

#[test]
fn every_category_has_unique_synset_and_parses_back() {
    let synsets: BTreeSet<_> = Category::ALL.iter().map(|c| c.synset()).collect();
    assert_eq!(synsets.len(), 12);
    for c in Category::ALL {
        assert_eq!(Category::parse(c.name()), Some(c));
        assert_eq!(Category::parse(c.synset()), Some(c));
    }
    assert_eq!(Category::parse("airplane"), Some(Category::Aeroplane));
    assert_eq!(Category::parse("unicorn"), None);
    assert_eq!(Category::Car.synset(), "02958343");
    assert_eq!(Category::Bicycle.synset(), "02834778");
}

#[test]
fn generation_is_deterministic_and_ids_are_hex() {
    for c in Category::ALL {
        let a = generate(c, 42, 3);
        let b = generate(c, 42, 3);
        assert_eq!(a, b, "{c:?}");
        assert_eq!(procgen::obj_text(&a), procgen::obj_text(&b));
        assert_eq!(a.model_id.len(), 16);
        assert!(a.model_id.chars().all(|ch| ch.is_ascii_hexdigit()));
        assert_ne!(a.model_id, generate(c, 43, 3).model_id);
        assert_ne!(a.model_id, generate(c, 42, 4).model_id);
    }
}

#[test]
fn parts_are_closed_outward_and_models_are_well_formed() {
    for c in Category::ALL {
        for i in 0..10 {
            let m = generate(c, 7, i);
            let mesh = &m.mesh;
            let n = mesh.triangles.len();
            assert!((60..=8000).contains(&n), "{c:?} #{i}: {n} triangles");
            assert!(mesh.positions.iter().flatten().all(|x| x.is_finite()));
            assert_eq!(mesh.material_ids.len(), n);
            assert!(
                mesh.materials.len() >= 3,
                "{c:?} #{i}: {} materials",
                mesh.materials.len()
            );
            let used: BTreeSet<u32> = mesh.material_ids.iter().copied().collect();
            assert!(
                used.len() >= 3,
                "{c:?} #{i}: only {} materials used",
                used.len()
            );
            assert!(mesh
                .material_ids
                .iter()
                .all(|&id| (id as usize) < mesh.materials.len()));
            // Written like ShapeNet's model_normalized: centred, box diagonal 1.
            let b = mesh.bounds().unwrap();
            let s = b.size();
            let diag = (s[0] * s[0] + s[1] * s[1] + s[2] * s[2]).sqrt();
            assert!((diag - 1.0).abs() < 1e-3, "{c:?} #{i}: diagonal {diag}");
            assert!(b.center().iter().all(|x| x.abs() < 1e-4));
            let mut covered = 0;
            for p in &m.parts {
                let tris: Vec<[u32; 3]> =
                    mesh.triangles[p.first_triangle..p.first_triangle + p.triangle_count].to_vec();
                assert!(
                    tris.iter()
                        .flatten()
                        .all(|&v| (v as usize) >= p.first_vertex
                            && (v as usize) < p.first_vertex + p.vertex_count),
                    "{c:?} #{i} part {} uses foreign vertices",
                    p.name
                );
                assert!(
                    closed_and_consistent(&tris),
                    "{c:?} #{i} part {} not closed/consistent",
                    p.name
                );
                let degenerate = tris
                    .iter()
                    .filter(|t| area(&mesh.positions, t) < 1e-10)
                    .count();
                assert_eq!(
                    degenerate, 0,
                    "{c:?} #{i} part {} has degenerate triangles",
                    p.name
                );
                let vol = signed_volume(&mesh.positions, &tris);
                assert!(
                    vol > 0.0,
                    "{c:?} #{i} part {} has signed volume {vol}",
                    p.name
                );
                covered += p.triangle_count;
            }
            assert_eq!(covered, n);
        }
    }
}

#[test]
fn categories_vary_across_indices() {
    for c in Category::ALL {
        let models: Vec<_> = (0..8).map(|i| generate(c, 11, i)).collect();
        let dims: BTreeSet<[i64; 3]> = models
            .iter()
            .map(|m| canonical(m).dims().map(|d| (d * 1000.0).round() as i64))
            .collect();
        assert!(
            dims.len() >= 7,
            "{c:?}: only {} distinct box shapes",
            dims.len()
        );
        let tris: BTreeSet<usize> = models.iter().map(|m| m.mesh.triangles.len()).collect();
        assert!(tris.len() >= 3, "{c:?}: triangle counts {tris:?}");
        let variants: BTreeSet<&str> = models.iter().map(|m| m.variant.as_str()).collect();
        assert!(variants.len() >= 2, "{c:?}: variants {variants:?}");
    }
}

/// Up is +Y and front is −Z in the files, so after the loader's change of
/// frame (+Z up, front −Y) parts sit where the category says.
#[test]
fn front_and_up_follow_the_category_conventions() {
    for i in 0..6 {
        for c in [Category::Car, Category::Bus, Category::Train] {
            let m = generate(c, 5, i);
            let mesh = canonical(&m);
            let d = mesh.dims();
            assert!(
                d[1] > d[0] && d[1] > d[2],
                "{c:?} #{i} not longest along y: {d:?}"
            );
            let hl = part_centroid(&m, &mesh, "headlight").expect("headlight");
            assert!(hl[1] < -0.3, "{c:?} #{i} headlight at y {}", hl[1]);
            let wheels = part_centroid(&m, &mesh, "wheel")
                .or_else(|| part_centroid(&m, &mesh, "car_0_wheel"));
            let w = wheels
                .or_else(|| part_centroid(&m, &mesh, "driver"))
                .expect("wheels");
            assert!(w[2] < 0.0, "{c:?} #{i} wheels above centre");
        }
        for c in [Category::Bicycle, Category::Motorbike] {
            let m = generate(c, 5, i);
            let mesh = canonical(&m);
            let f = part_centroid(&m, &mesh, "wheel_front").unwrap();
            let r = part_centroid(&m, &mesh, "wheel_rear").unwrap();
            assert!(f[1] < r[1], "{c:?} #{i}: front wheel behind rear");
        }
        let m = generate(Category::Chair, 5, i);
        let mesh = canonical(&m);
        let seat = part_centroid(&m, &mesh, "seat").unwrap();
        let back = part_centroid(&m, &mesh, "back")
            .or_else(|| part_centroid(&m, &mesh, "slat"))
            .unwrap();
        assert!(
            back[1] > seat[1] && back[2] > seat[2],
            "chair #{i}: back not behind/above seat"
        );
        let m = generate(Category::Sofa, 5, i);
        let mesh = canonical(&m);
        let seat = part_centroid(&m, &mesh, "seat_cushion").unwrap();
        let back = part_centroid(&m, &mesh, "back_frame").unwrap();
        assert!(back[1] > seat[1], "sofa #{i}: back in front of seat");
        let m = generate(Category::TvMonitor, 5, i);
        let mesh = canonical(&m);
        let screen = part_centroid(&m, &mesh, "screen").unwrap();
        let panel = part_centroid(&m, &mesh, "panel").unwrap();
        assert!(screen[1] < panel[1], "monitor #{i}: screen not facing −y");
        let m = generate(Category::Bottle, 5, i);
        let d = canonical(&m).dims();
        assert!(d[2] > d[0] && d[2] > d[1], "bottle #{i} not upright: {d:?}");
        let m = generate(Category::Aeroplane, 5, i);
        let mesh = canonical(&m);
        let fin = part_centroid(&m, &mesh, "fin").unwrap();
        let wing = part_centroid(&m, &mesh, "wing").unwrap();
        assert!(
            fin[1] > wing[1] && fin[2] > wing[2],
            "aeroplane #{i}: fin not behind/above wings"
        );
    }
}

fn files_under(root: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.insert(
                    p.strip_prefix(root).unwrap().to_path_buf(),
                    std::fs::read(&p).unwrap(),
                );
            }
        }
    }
    out
}

#[test]
fn written_collection_loads_with_expected_counts_and_boxes() {
    let dir = tempfile::tempdir().unwrap();
    let written = procgen::write_collection(dir.path(), &Category::ALL, 2, 9).unwrap();
    assert_eq!(written.len(), 24);
    // Written in (category, index) order.
    for (k, w) in written.iter().enumerate() {
        assert_eq!(w.category, Category::ALL[k / 2]);
        let m = generate(w.category, 9, (k % 2) as u64);
        assert_eq!(m.model_id, w.model_id);
        let models = w.obj_path.parent().unwrap();
        assert_eq!(models.file_name().unwrap(), "models");
        assert_eq!(
            models
                .parent()
                .unwrap()
                .file_name()
                .unwrap()
                .to_str()
                .unwrap(),
            w.model_id
        );
        assert!(models.join("model_normalized.mtl").is_file());
        let loaded = load(&w.obj_path, &LoadOptions::default()).unwrap();
        assert_eq!(loaded.mesh.triangles.len(), m.mesh.triangles.len());
        assert_eq!(loaded.mesh.positions.len(), m.mesh.positions.len());
        let want = canonical(&m).dims();
        for k in 0..3 {
            assert!(
                (loaded.dims[k] - want[k]).abs() < 1e-4,
                "{:?}: dims {:?} vs {:?}",
                w.obj_path,
                loaded.dims,
                want
            );
        }
        // The json's box is the box of what was written.
        let j: serde_json::Value =
            serde_json::from_slice(&std::fs::read(models.join("model_normalized.json")).unwrap())
                .unwrap();
        assert_eq!(j["id"], w.model_id.as_str());
        assert_eq!(
            j["numVertices"].as_u64().unwrap() as usize,
            m.mesh.positions.len()
        );
        for k in 0..3 {
            assert!((j["min"][k].as_f64().unwrap() - loaded.raw_bounds.min[k] as f64).abs() < 1e-5);
            assert!((j["max"][k].as_f64().unwrap() - loaded.raw_bounds.max[k] as f64).abs() < 1e-5);
        }
        let mtl = std::fs::read_to_string(models.join("model_normalized.mtl")).unwrap();
        assert_eq!(mtl.matches("newmtl ").count(), m.mesh.materials.len());
        assert_eq!(mtl.matches("\nKd ").count(), m.mesh.materials.len());
    }
    let tax: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("taxonomy.json")).unwrap()).unwrap();
    let tax = tax.as_array().unwrap();
    assert_eq!(tax.len(), 12);
    for (t, c) in tax.iter().zip(Category::ALL) {
        assert_eq!(t["synsetId"], c.synset());
        assert_eq!(t["numInstances"], 2);
        assert!(t["children"].as_array().unwrap().is_empty());
        assert!(t["name"].as_str().unwrap().len() > 2);
    }
    // Writing again gives the same bytes.
    let dir2 = tempfile::tempdir().unwrap();
    procgen::write_collection(dir2.path(), &Category::ALL, 2, 9).unwrap();
    assert_eq!(files_under(dir.path()), files_under(dir2.path()));
}

#[test]
fn committed_fixtures_regenerate_byte_for_byte() {
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/shapenet");
    let dir = tempfile::tempdir().unwrap();
    procgen::write_collection(dir.path(), &Category::ALL, 6, 1).unwrap();
    let want = files_under(&fixtures);
    let got = files_under(dir.path());
    assert_eq!(want.len(), 72 * 3 + 1, "fixture file count");
    assert_eq!(
        want.keys().collect::<Vec<_>>(),
        got.keys().collect::<Vec<_>>()
    );
    for (k, v) in &want {
        assert!(
            v == &got[k],
            "{} differs from a fresh `gen-models --seed 1`",
            k.display()
        );
    }
    let total: usize = want.values().map(|v| v.len()).sum();
    assert!(total < 5_000_000, "fixtures are {total} bytes");
}

#[test]
fn meshes_of_a_target_triangle_count_stay_closed() {
    for (c, target) in [
        (Category::Car, 1000),
        (Category::Chair, 10_000),
        (Category::Aeroplane, 100_000),
    ] {
        let base = generate(c, 2, 0).mesh;
        let m = mesh_with_triangles(c, 2, 0, target);
        let n = m.triangles.len();
        assert!(n == target || n == target + 1, "{c:?}: {n} for {target}");
        assert!(
            closed_and_consistent(&m.triangles),
            "{c:?} refined mesh not closed"
        );
        assert_eq!(m.material_ids.len(), n);
        let (a, b) = (base.bounds().unwrap(), m.bounds().unwrap());
        for k in 0..3 {
            assert!((a.min[k] - b.min[k]).abs() < 0.02 && (a.max[k] - b.max[k]).abs() < 0.02);
        }
    }
    // Refinement alone keeps the surface (volume) and hits the count.
    let mut m = generate(Category::TvMonitor, 1, 1).mesh;
    let v0 = signed_volume(&m.positions, &m.triangles);
    procgen::refine_to(&mut m, 5000);
    assert!(m.triangles.len() >= 5000 && m.triangles.len() <= 5001);
    let v1 = signed_volume(&m.positions, &m.triangles);
    assert!((v0 - v1).abs() < 1e-6 * v0.abs().max(1e-6), "{v0} vs {v1}");
}

#[test]
fn cli_writes_a_collection_and_rejects_bad_categories() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("coll");
    let st = viewdex(&[
        "gen-models",
        out.to_str().unwrap(),
        "--per-category",
        "3",
        "--seed",
        "4",
        "--categories",
        "chair,car",
    ]);
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    let stdout = String::from_utf8_lossy(&st.stdout);
    assert!(stdout.contains("wrote 6 models"), "{stdout}");
    for c in [Category::Chair, Category::Car] {
        let n = std::fs::read_dir(out.join(c.synset())).unwrap().count();
        assert_eq!(n, 3);
        for i in 0..3 {
            let m = generate(c, 4, i);
            let obj = out
                .join(c.synset())
                .join(&m.model_id)
                .join("models/model_normalized.obj");
            assert_eq!(std::fs::read_to_string(obj).unwrap(), procgen::obj_text(&m));
        }
    }
    assert!(!out.join(Category::Bus.synset()).exists());
    let tax: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("taxonomy.json")).unwrap()).unwrap();
    assert_eq!(tax.as_array().unwrap().len(), 2);

    let bad = viewdex(&[
        "gen-models",
        out.to_str().unwrap(),
        "--categories",
        "chair,unicorn",
    ]);
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("unicorn"));
}

#[test]
fn cli_refuses_a_non_empty_folder_without_force() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("old.txt"), b"x").unwrap();
    let run = |force: bool| {
        let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_viewdex"));
        c.arg("gen-models")
            .arg(dir.path())
            .args(["--per-category", "1", "--categories", "bottle"]);
        if force {
            c.arg("--force");
        }
        c.output().unwrap()
    };
    let o = run(false);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("not empty"));
    assert!(run(true).status.success());
}

/// Sailplanes, flying wings and galleys are shaped like the real ones they
/// stand for: long thin wings, no tailplane, oars along a long hull.
#[test]
fn new_sub_types_have_their_structure() {
    let find = |c: Category, v: &str| {
        (0..64)
            .map(|i| generate(c, 3, i))
            .find(|m| m.variant == v)
            .unwrap_or_else(|| panic!("no {v} in 64 {c:?} models"))
    };
    let has = |m: &GeneratedModel, p: &str| m.parts.iter().any(|x| x.name.starts_with(p));
    let g = find(Category::Aeroplane, "glider");
    let d = canonical(&g).dims();
    assert!(d[0] > 1.6 * d[1], "glider span/length {d:?}");
    assert!(has(&g, "stabiliser") && has(&g, "fin"));
    let w = find(Category::Aeroplane, "flyingwing");
    let d = canonical(&w).dims();
    assert!(d[0] > 1.8 * d[1], "flying wing span/length {d:?}");
    assert!(!has(&w, "stabiliser") && has(&w, "fin"));
    let s = find(Category::Boat, "galley");
    let d = canonical(&s).dims();
    assert!(
        d[1] > d[0] && d[1] > d[2],
        "galley not longest along y: {d:?}"
    );
    assert!(has(&s, "mast") && has(&s, "sternpost") && has(&s, "stempost"));
    let mesh = canonical(&s);
    let stern = part_centroid(&s, &mesh, "sternpost").unwrap();
    let stem = part_centroid(&s, &mesh, "stempost").unwrap();
    assert!(stem[1] < stern[1], "galley bow (−y) behind its stern");
}

#[test]
fn cli_keeps_only_the_asked_variants() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("coll");
    let o = viewdex(&[
        "gen-models",
        out.to_str().unwrap(),
        "--per-category",
        "3",
        "--seed",
        "9",
        "--categories",
        "aeroplane,boat",
        "--variants",
        "glider,flyingwing,galley",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for (c, kinds) in [
        (Category::Aeroplane, &["glider", "flyingwing"][..]),
        (Category::Boat, &["galley"][..]),
    ] {
        // The first three indices of those sub-types, byte for byte as generated.
        let want: Vec<GeneratedModel> = (0..64)
            .map(|i| generate(c, 9, i))
            .filter(|m| kinds.contains(&m.variant.as_str()))
            .take(3)
            .collect();
        assert_eq!(want.len(), 3);
        assert_eq!(std::fs::read_dir(out.join(c.synset())).unwrap().count(), 3);
        for m in &want {
            let obj = out
                .join(c.synset())
                .join(&m.model_id)
                .join("models/model_normalized.obj");
            assert_eq!(std::fs::read_to_string(obj).unwrap(), procgen::obj_text(m));
        }
    }
    let bad = viewdex(&[
        "gen-models",
        dir.path().join("b").to_str().unwrap(),
        "--categories",
        "car",
        "--variants",
        "glider",
    ]);
    assert_eq!(bad.status.code(), Some(2));
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(
        err.contains("car: only 0 of 6") && err.contains("sedan"),
        "{err}"
    );
}

/// `--generator 1` still writes the collections the shipped networks were
/// trained on (`tools/train-shipped.sh` asks for it): the 72 fixture models
/// of version 1 (`fixtures/shapenet` until 2026-12-18), pinned by a CRC-32
/// over their paths and bytes.
#[test]
fn generator_1_writes_its_old_models_byte_for_byte() {
    let dir = tempfile::tempdir().unwrap();
    let spec = procgen::CollectionSpec {
        per_category: 6,
        seed: 1,
        variants: &[],
        generator: 1,
    };
    procgen::write_collection_of(dir.path(), &Category::ALL, &spec).unwrap();
    let files = files_under(dir.path());
    assert_eq!(files.len(), 72 * 3 + 1);
    let mut h = crc32fast::Hasher::new();
    for (k, v) in &files {
        h.update(k.to_str().unwrap().as_bytes());
        h.update(v);
    }
    assert_eq!(format!("{:08x}", h.finalize()), "e91576b0");
    // Version 1 has none of version 2's new sub-types.
    for i in 0..24 {
        let v = procgen::generate_as(Category::Aeroplane, 5, i, 1.0, 1).variant;
        assert!(!["glider", "flyingwing"].contains(&v.as_str()), "{v}");
        let v = procgen::generate_as(Category::Boat, 5, i, 1.0, 1).variant;
        assert_ne!(v, "galley");
    }
}
