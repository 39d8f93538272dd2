//! Issue 13's acceptance on a subset that fits the test budget: the whole
//! orient stage (blind solve, matcher verification, the acceptance rules)
//! on the first frame of the hard generator's scenes 000–003 of seed 1,
//! with the default `exp.toml` the generator writes (mission + TLE only).
//!
//! Measured (docs/blind_accuracy.md, commit 7e1a1b9): 0.272°, rejected
//! (every hypothesis wrong), 0.348°, 0.270°. Each found pointing must be
//! within 0.5° of the truth, and the scene whose hypotheses are all wrong
//! must end without a pointing (rejected), never with a wrong one.
//!
//! Needs the shared data set (the regional crops the photos are rendered
//! from): skipped with a notice without it, a failure under `CI=true`.

use std::path::Path;
use std::process::Command;

use issgeo_suite::{issgeo_bin, run_ok};

fn json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn orient_stage_points_hard_scenes_within_half_a_degree_or_rejects_them() {
    if issgeo_suite::shared_data("textures/regional_z8").is_none() {
        return;
    }
    let shared = issgeo::testing::shared_data_root();
    let tmp = tempfile::tempdir().unwrap();
    let scenes = tmp.path().join("scenes");
    run_ok(
        Command::new(issgeo_bin())
            .env("ISSGEO_SHARED_DATA", &shared)
            .args([
                "synth",
                scenes.to_str().unwrap(),
                "--scenes",
                "4",
                "--seed",
                "1",
            ]),
        "issgeo synth --scenes 4 --seed 1",
    );
    // Scene 001 (7 lights at 66 mm): the blind solver's hypotheses are all
    // wrong, and the orient stage must say so.
    let expect_rejected = ["scene_001"];
    let mut errors = Vec::new();
    for i in 0..4 {
        let name = format!("scene_{i:03}");
        let src = scenes.join(&name);
        let exp = tmp.path().join("first").join(&name);
        std::fs::create_dir_all(exp.join("raw")).unwrap();
        for f in ["exp.toml", "iss.tle", "truth.json"] {
            std::fs::copy(src.join(f), exp.join(f)).unwrap();
        }
        let mut photos: Vec<_> = std::fs::read_dir(src.join("raw"))
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        photos.sort();
        let first = &photos[0];
        std::fs::copy(first, exp.join("raw").join(first.file_name().unwrap())).unwrap();
        let id = first.file_stem().unwrap().to_str().unwrap().to_owned();
        // `orient` exits 2 when no frame got a pointing: that is the
        // expected outcome of the rejected scene, so run it either way.
        let out = Command::new(issgeo_bin())
            .args(["orient", exp.to_str().unwrap()])
            .output()
            .unwrap();
        let log = String::from_utf8_lossy(&out.stdout).into_owned()
            + &String::from_utf8_lossy(&out.stderr);
        let record = exp.join("orient").join(format!("{id}.json"));
        if expect_rejected.contains(&name.as_str()) {
            assert!(
                !record.exists(),
                "{name}: a pointing was accepted where every hypothesis is wrong\n{log}"
            );
            assert!(
                log.contains("no pointing"),
                "{name}: no reason given\n{log}"
            );
            continue;
        }
        assert!(out.status.success(), "{name}: orient failed\n{log}");
        run_ok(
            Command::new(issgeo_bin()).args([
                "eval",
                "--pointing-from",
                "orient",
                exp.to_str().unwrap(),
            ]),
            "issgeo eval --pointing-from orient",
        );
        let eval = json(&exp.join("eval.json"));
        let frame = &eval["pointing"]["frames"][0];
        assert_eq!(frame["id"], id.as_str(), "{eval}");
        let err = frame["error_deg"]
            .as_f64()
            .unwrap_or_else(|| panic!("{name}: no pointing error in {eval}\n{log}"));
        errors.push((name.clone(), err));
    }
    assert!(
        errors.iter().all(|(_, e)| *e <= 0.5),
        "pointing errors (deg): {errors:?}"
    );
    assert_eq!(errors.len(), 3, "{errors:?}");
}
