//! `issgeo refine` through the binary: the subcommand exists, does nothing
//! when `[flow] enabled = false`, stops with the reference's name when the
//! reference is missing, and leaves frames without a first georeferencing
//! alone. (The stage itself is tested on a synthetic frame with known truth
//! in `issgeo::pipeline::refine`.)

use issgeo_suite::run_issgeo;

#[test]
fn refine_subcommand_reports_its_configuration_and_missing_inputs() {
    let dir = tempfile::tempdir().unwrap();
    let exp = dir.path().join("exp");
    std::fs::create_dir_all(exp.join("raw")).unwrap();
    // A frame without any earlier stage's output.
    std::fs::write(exp.join("raw/ISS067-E-000001.JPG"), b"not read by refine").unwrap();
    let e = exp.to_str().unwrap();

    std::fs::write(exp.join("exp.toml"), "[flow]\nenabled = false\n").unwrap();
    let o = run_issgeo(&["refine", e], dir.path());
    assert!(o.success, "{}\n{}", o.stdout, o.stderr);
    assert!(o.stdout.contains("disabled"), "{}", o.stdout);

    std::fs::write(exp.join("exp.toml"), "[viirs]\nreference = \"nope.tif\"\n").unwrap();
    let o = run_issgeo(&["refine", e], dir.path());
    assert!(!o.success);
    assert!(o.stderr.contains("nope.tif"), "{}", o.stderr);

    std::fs::write(exp.join("exp.toml"), "").unwrap();
    let o = run_issgeo(&["refine", e, "--frames", "1..1"], dir.path());
    assert!(o.success, "{}\n{}", o.stdout, o.stderr);
    assert!(o.stdout.contains("1 ok"), "{}", o.stdout);
    assert!(!exp.join("geo2/ISS067-E-000001_rect.tif").exists());

    std::fs::write(
        exp.join("exp.toml"),
        "[flow]\nwindow = { x0 = 0.9, x1 = 0.1 }\n",
    )
    .unwrap();
    let o = run_issgeo(&["refine", e], dir.path());
    assert!(!o.success);
    assert!(
        o.stderr.contains("flow") && o.stderr.contains("x0"),
        "{}",
        o.stderr
    );
}
