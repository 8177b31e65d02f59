//! Replays every committed fuzz input on stable, through the very cases the
//! libFuzzer targets run (`fuzz/fuzz_targets/cases.rs`): the minimised
//! corpora (`fuzz/corpus/<target>/`, what `tools/fuzz.sh` grew) and every
//! input that ever crashed a target (`fuzz/regressions/<target>/`, kept
//! forever). An escaped panic fails the test and names the file.

#[path = "../fuzz/fuzz_targets/cases.rs"]
mod cases;

use std::path::Path;

fn replay(target: &str, case: fn(&[u8])) -> usize {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz");
    let mut n = 0;
    for dir in ["corpus", "regressions"] {
        let Ok(entries) = std::fs::read_dir(root.join(dir).join(target)) else {
            continue;
        };
        let mut files: Vec<_> = entries.flatten().map(|e| e.path()).collect();
        files.sort();
        for f in files {
            if !f.is_file() || f.extension().is_some_and(|e| e == "md") {
                continue;
            }
            let data = std::fs::read(&f).unwrap();
            let r = std::panic::catch_unwind(|| case(&data));
            assert!(r.is_ok(), "{target}: {} panicked", f.display());
            n += 1;
        }
    }
    n
}

#[test]
fn mesh_obj_inputs_replay_cleanly() {
    assert!(replay("mesh_obj", cases::mesh_obj) > 0);
}

#[test]
fn mesh_gltf_inputs_replay_cleanly() {
    assert!(replay("mesh_gltf", cases::mesh_gltf) > 0);
}

#[test]
fn photo_inputs_replay_cleanly() {
    assert!(replay("photo", cases::photo) > 0);
}

#[test]
fn index_reader_inputs_replay_cleanly() {
    let n = replay("index_reader", cases::index_reader);
    cases::remove_index_scratch();
    assert!(n > 0);
}
