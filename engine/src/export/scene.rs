//! Camera poses of a timelapse as one JSON file (`scene/scene.json`) for
//! other tools: `scripts/blender_scene.py` rebuilds the textured Earth and
//! the camera of a chosen frame in Blender.
//!
//! Conventions of the file (stated in it too):
//! - positions are ECEF metres (`position_ecef_m`) and kilometres
//!   (`position_ecef_km`, Blender's unit in the script);
//! - `rot_cam_to_ecef_rows` is the 3×3 matrix taking camera-frame vectors
//!   to ECEF, row-major; its columns are the camera axes x (image right),
//!   y (image up), z (backwards: the camera looks along −z), which is
//!   Blender's camera convention; `quat_cam_to_ecef_wxyz` is the same
//!   rotation as a unit quaternion (w, x, y, z);
//! - intrinsics: focal length in px and mm, principal point in px (the
//!   image centre: issgeo has no principal-point offset), size in px,
//!   radial distortion k1 (normalised coordinates, see
//!   `camera::Intrinsics::k1`; Blender's camera has none), sensor in mm;
//! - the Earth: WGS84 or a sphere (radii in km), texture = the experiment's
//!   equirectangular night-lights image (column 0 = 180° W, row 0 = 90° N,
//!   geodetic latitude).
//!
//! A frame's camera is its fitted one (`gcps/<id>_camera.json`, source
//! "fitted") or else the camera of its render (`sim/<id>_sim.json`, source
//! "render"); frames with neither are left out, and so are frames whose
//! camera file cannot be read or holds a matrix that is not a rotation
//! (listed in [`SceneSummary::skipped`] with why: the pipeline records them
//! as the frame's status).

use std::path::{Path, PathBuf};

use glam::{DMat3, DQuat};
use serde::{Deserialize, Serialize};

use crate::earth::{EarthModel, WGS84_A_M, WGS84_B_M};
use crate::pipeline::context::Context;
use crate::pipeline::layout::{Frame, FrameState, StatusFile};
use crate::pipeline::stages::FrameCamera;
use crate::{Error, Result};

/// `scene.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SceneFile {
    /// Text restating the conventions above.
    pub conventions: String,
    pub earth: SceneEarth,
    /// Absolute path of the night-lights texture.
    pub texture: PathBuf,
    pub frames: Vec<SceneCamera>,
}

/// The Earth of the scene.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SceneEarth {
    /// "wgs84" or "sphere".
    pub model: String,
    pub equatorial_radius_km: f64,
    pub polar_radius_km: f64,
}

/// One frame's camera.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SceneCamera {
    pub id: String,
    /// "fitted" or "render".
    pub source: String,
    /// QC / pipeline state of the frame ("ok", "low_confidence", ...).
    pub state: String,
    pub time_utc: chrono::DateTime<chrono::Utc>,
    pub position_ecef_m: [f64; 3],
    pub position_ecef_km: [f64; 3],
    pub rot_cam_to_ecef_rows: [[f64; 3]; 3],
    pub quat_cam_to_ecef_wxyz: [f64; 4],
    pub width_px: u32,
    pub height_px: u32,
    pub focal_px: f64,
    pub focal_mm: f64,
    pub principal_point_px: [f64; 2],
    pub sensor_mm: [f64; 2],
    pub k1: f64,
    pub yaw_deg: f64,
    pub pitch_deg: f64,
    pub roll_deg: f64,
}

const CONVENTIONS: &str = "ECEF (x: lon 0 on the equator, z: north pole); \
rot_cam_to_ecef_rows is row-major, its columns are the camera axes x right, y up, z backwards \
(the camera looks along -z, as a Blender camera); quat_cam_to_ecef_wxyz the same rotation; \
pixels: (0,0) top-left corner, centres at +0.5; texture: equirectangular, column 0 = 180 W, \
row 0 = 90 N, geodetic latitude";

impl SceneCamera {
    /// The record of a frame camera.
    pub fn of(c: &FrameCamera, source: &str, state: &str) -> SceneCamera {
        let r = DMat3::from_cols_array(&c.rot_cam_to_ecef);
        let rows = [
            r.row(0).to_array(),
            r.row(1).to_array(),
            r.row(2).to_array(),
        ];
        // Orthonormalise before the quaternion (the fit keeps R orthonormal
        // to ~1e-15; from_mat3 assumes it is).
        let q = DQuat::from_mat3(&r).normalize();
        let k = &c.intrinsics;
        let p = c.position_ecef_m;
        SceneCamera {
            id: c.frame.clone(),
            source: source.into(),
            state: state.into(),
            time_utc: c.time_utc,
            position_ecef_m: p,
            position_ecef_km: [p[0] / 1000.0, p[1] / 1000.0, p[2] / 1000.0],
            rot_cam_to_ecef_rows: rows,
            quat_cam_to_ecef_wxyz: [q.w, q.x, q.y, q.z],
            width_px: k.width_px,
            height_px: k.height_px,
            focal_px: k.focal_px(),
            focal_mm: k.focal_m * 1000.0,
            principal_point_px: [0.5 * f64::from(k.width_px), 0.5 * f64::from(k.height_px)],
            sensor_mm: [k.sensor_width_m * 1000.0, k.sensor_height_m * 1000.0],
            k1: k.k1,
            yaw_deg: c.yaw_deg,
            pitch_deg: c.pitch_deg,
            roll_deg: c.roll_deg,
        }
    }
}

impl SceneEarth {
    pub fn of(e: &EarthModel) -> SceneEarth {
        match *e {
            EarthModel::Sphere { radius_m } => SceneEarth {
                model: "sphere".into(),
                equatorial_radius_km: radius_m / 1000.0,
                polar_radius_km: radius_m / 1000.0,
            },
            EarthModel::Wgs84 => SceneEarth {
                model: "wgs84".into(),
                equatorial_radius_km: WGS84_A_M / 1000.0,
                polar_radius_km: WGS84_B_M / 1000.0,
            },
        }
    }
}

/// Lower-case snake name of a state, as in `status.json`.
pub fn state_name(s: FrameState) -> &'static str {
    match s {
        FrameState::Ok => "ok",
        FrameState::LowConfidence => "low_confidence",
        FrameState::Rejected => "rejected",
        FrameState::Missing => "missing",
    }
}

/// Write `<path>` (a [`SceneFile`]) atomically.
pub fn save_scene(path: &Path, scene: &SceneFile) -> Result<()> {
    let text = serde_json::to_string_pretty(scene)
        .map_err(|e| Error::param("scene.json", e.to_string()))?;
    crate::io::write_bytes_atomic(path, text.as_bytes())
}

/// What [`write_scene`] wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneSummary {
    pub path: PathBuf,
    /// IDs of the frames in the scene.
    pub included: Vec<String>,
    /// Frames with a camera file that could not be used: (ID, why, naming
    /// the file).
    pub skipped: Vec<(String, String)>,
}

/// The camera of a frame for the scene: the fitted one, else the render's;
/// `Ok(None)` when it has neither, an error naming the file when the file
/// cannot be read or its matrix is not a rotation.
pub fn scene_camera(
    exp: &crate::pipeline::Experiment,
    f: &Frame,
) -> Result<Option<(FrameCamera, &'static str)>> {
    let (path, source) = if exp.camera_json(&f.id).exists() {
        (exp.camera_json(&f.id), "fitted")
    } else if exp.sim_camera_json(&f.id).exists() {
        (exp.sim_camera_json(&f.id), "render")
    } else {
        return Ok(None);
    };
    // `load` refuses a matrix that is not a rotation, naming the file.
    Ok(Some((FrameCamera::load(&path)?, source)))
}

/// `scene/scene.json` of an experiment: every frame with a usable camera
/// (see the module doc). A frame whose camera cannot be used is left out
/// and named in [`SceneSummary::skipped`]; an experiment without any usable
/// camera is an error ([`Error::NoData`]).
pub fn write_scene(ctx: &Context, frames: &[Frame], status: &StatusFile) -> Result<SceneSummary> {
    let exp = &ctx.exp;
    let mut cams = Vec::new();
    let mut skipped = Vec::new();
    for f in frames {
        let state = status
            .frames
            .get(&f.id.to_string())
            .map_or("ok", |s| state_name(s.state));
        match scene_camera(exp, f) {
            Ok(Some((c, source))) => cams.push(SceneCamera::of(&c, source, state)),
            Ok(None) => {}
            Err(e) => skipped.push((f.id.to_string(), format!("scene: {e}"))),
        }
    }
    if cams.is_empty() {
        return Err(Error::no_data(format!(
            "no frame of {} has a usable camera (gcps/<id>_camera.json or sim/<id>_sim.json){}",
            exp.root.display(),
            if skipped.is_empty() {
                ": run `issgeo simulate` or `issgeo match` first".to_string()
            } else {
                format!(
                    "; {} left out: {}",
                    skipped.len(),
                    skipped
                        .iter()
                        .map(|(_, why)| why.as_str())
                        .collect::<Vec<_>>()
                        .join("; ")
                )
            }
        )));
    }
    let texture =
        std::fs::canonicalize(&ctx.texture_path).map_err(|e| Error::io(&ctx.texture_path, e))?;
    let included = cams.iter().map(|c| c.id.clone()).collect();
    let scene = SceneFile {
        conventions: CONVENTIONS.into(),
        earth: SceneEarth::of(&ctx.earth),
        texture,
        frames: cams,
    };
    let out = exp.root.join("scene").join("scene.json");
    save_scene(&out, &scene)?;
    Ok(SceneSummary {
        path: out,
        included,
        skipped,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::{Camera, Intrinsics, OrientationMode, Pointing};
    use glam::DVec3;

    /// A camera 420 km above (lat, lon), 320 × 214 px, 24 mm lens, looking
    /// 20° off nadir towards north.
    pub(crate) fn test_camera(lat_deg: f64, lon_deg: f64) -> Camera {
        test_camera_at_pitch(lat_deg, lon_deg, 20.0)
    }

    pub(crate) fn test_camera_at_pitch(lat_deg: f64, lon_deg: f64, pitch_deg: f64) -> Camera {
        let earth = EarthModel::Wgs84;
        let pos = earth.to_ecef(crate::earth::Geodetic {
            lat_rad: lat_deg.to_radians(),
            lon_rad: lon_deg.to_radians(),
            height_m: 420e3,
        });
        // Eastward-ish velocity.
        let vel = DVec3::Z.cross(pos).normalize() * 7660.0;
        let k = Intrinsics {
            width_px: 320,
            height_px: 214,
            focal_m: 0.024,
            sensor_width_m: 0.0359,
            sensor_height_m: 0.0240,
            k1: 0.0,
        };
        Camera::place(
            k,
            &earth,
            pos,
            vel,
            &Pointing::from_degrees(0.0, pitch_deg, 0.0, OrientationMode::North),
        )
    }

    pub(crate) fn frame_camera(cam: &Camera) -> FrameCamera {
        FrameCamera {
            frame: "ISS999-E-000001".into(),
            time_utc: "2022-03-01T02:00:00Z".parse().unwrap(),
            position_ecef_m: cam.position_ecef_m.to_array(),
            rot_cam_to_ecef: cam.rot_cam_to_ecef.to_cols_array(),
            intrinsics: cam.intrinsics,
            yaw_deg: 0.0,
            pitch_deg: 0.0,
            roll_deg: 0.0,
            focal_scale: 1.0,
            rms_px: 0.0,
            median_px: 0.0,
            inliers: 0,
            observations: 0,
            sigma_yaw_deg: None,
            sigma_pitch_deg: None,
            sigma_roll_deg: None,
            sigma_focal_scale: None,
        }
    }

    #[test]
    fn pose_record_is_consistent() {
        let cam = test_camera(48.9, 2.3);
        let s = SceneCamera::of(&frame_camera(&cam), "fitted", "ok");
        // The rows rebuild the matrix; the quaternion is the same rotation.
        let rows = s.rot_cam_to_ecef_rows;
        let q = s.quat_cam_to_ecef_wxyz;
        let q = DQuat::from_xyzw(q[1], q[2], q[3], q[0]);
        for (axis, v) in [DVec3::X, DVec3::Y, DVec3::Z].into_iter().enumerate() {
            let by_rows = DVec3::new(
                DVec3::from(rows[0]).dot(v),
                DVec3::from(rows[1]).dot(v),
                DVec3::from(rows[2]).dot(v),
            );
            let by_matrix = cam.rot_cam_to_ecef * v;
            assert!((by_rows - by_matrix).length() < 1e-12, "axis {axis}");
            assert!((q * v - by_matrix).length() < 1e-9, "axis {axis}");
        }
        // The optical axis (−z) points 20° off nadir.
        let fwd = -(q * DVec3::Z);
        let off_nadir = fwd
            .dot(-cam.position_ecef_m.normalize())
            .acos()
            .to_degrees();
        assert!((off_nadir - 20.0).abs() < 0.3, "{off_nadir}");
        // Intrinsics: focal px = W · f / sensor width; centre principal point.
        assert!((s.focal_px - 320.0 * 24.0 / 35.9).abs() < 1e-9);
        assert_eq!(s.principal_point_px, [160.0, 107.0]);
        assert!((s.position_ecef_km[0] * 1000.0 - s.position_ecef_m[0]).abs() < 1e-6);
        assert!((s.sensor_mm[0] - 35.9).abs() < 1e-12);
    }

    #[test]
    fn a_camera_that_is_not_a_rotation_is_skipped_and_named() {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path();
        for d in ["raw", "gcps", "sim"] {
            std::fs::create_dir_all(root.join(d)).unwrap();
        }
        image::GrayImage::new(8, 4)
            .save(root.join("tex.png"))
            .unwrap();
        std::fs::write(root.join("exp.toml"), "[paths]\ntexture = \"tex.png\"\n").unwrap();
        let ids = ["ISS999-E-000001", "ISS999-E-000002", "ISS999-E-000003"];
        for id in ids {
            std::fs::write(root.join("raw").join(format!("{id}.JPG")), b"x").unwrap();
        }
        // Frame 1: straight down (pitch exactly 0, the case that used to
        // give a non-rotation); frame 2: a render camera whose matrix is
        // not a rotation; frame 3: no camera at all.
        let mut good = frame_camera(&test_camera_at_pitch(48.9, 2.3, 0.0));
        good.frame = ids[0].into();
        good.save(&root.join("gcps").join(format!("{}_camera.json", ids[0])))
            .unwrap();
        let mut bad = good.clone();
        bad.frame = ids[1].into();
        bad.rot_cam_to_ecef[0] = bad.rot_cam_to_ecef[3];
        bad.rot_cam_to_ecef[1] = bad.rot_cam_to_ecef[4];
        bad.rot_cam_to_ecef[2] = bad.rot_cam_to_ecef[5];
        let bad_path = root.join("sim").join(format!("{}_sim.json", ids[1]));
        bad.save(&bad_path).unwrap();
        let exp = crate::pipeline::Experiment::open(root).unwrap();
        let frames = exp.frames().unwrap();
        let ctx = Context::new(exp).unwrap();
        let s = write_scene(&ctx, &frames, &StatusFile::default()).unwrap();
        assert_eq!(s.included, [ids[0]]);
        assert_eq!(s.skipped.len(), 1, "{:?}", s.skipped);
        let (id, why) = &s.skipped[0];
        assert_eq!(id, ids[1]);
        assert!(
            why.contains(&bad_path.display().to_string()) && why.contains("not a rotation"),
            "{why}"
        );
        let file: SceneFile =
            serde_json::from_str(&std::fs::read_to_string(&s.path).unwrap()).unwrap();
        assert_eq!(file.frames.len(), 1);
        // Nothing usable at all: NoData, naming what was left out.
        std::fs::remove_file(root.join("gcps").join(format!("{}_camera.json", ids[0]))).unwrap();
        match write_scene(&ctx, &frames, &StatusFile::default()) {
            Err(e @ Error::NoData { .. }) => {
                assert!(e.to_string().contains("not a rotation"), "{e}")
            }
            other => panic!("expected NoData, got {other:?}"),
        }
    }

    /// Blender headless: rebuild the scene with `scripts/blender_scene.py`,
    /// render it small, and check that the brightest city lands where
    /// issgeo's own render puts it. Runs only when `blender` is on PATH.
    #[test]
    fn blender_rebuilds_the_scene() {
        if std::process::Command::new("blender")
            .arg("--version")
            .output()
            .is_err()
        {
            eprintln!("note: blender is not on PATH; skipping the Blender scene check");
            return;
        }
        let texture_path =
            crate::pipeline::context::bundled_data("textures/BlackMarble_VIIRS_4096x2048.jpg");
        let texture = crate::texture::Texture::load(&texture_path).unwrap();
        // Looking at Paris at night: the city is the brightest blob of the view.
        let cam = test_camera(47.6, 2.35);
        let earth = EarthModel::Wgs84;
        let ours = crate::render::render(
            &cam,
            &earth,
            &texture,
            None,
            &crate::render::RenderOptions::default(),
        )
        .unwrap()
        .to_gray8();
        let dir = tempfile::tempdir().unwrap();
        let scene = SceneFile {
            conventions: CONVENTIONS.into(),
            earth: SceneEarth::of(&earth),
            texture: std::fs::canonicalize(&texture_path).unwrap(),
            frames: vec![SceneCamera::of(&frame_camera(&cam), "fitted", "ok")],
        };
        let json = dir.path().join("scene.json");
        save_scene(&json, &scene).unwrap();
        let png = dir.path().join("blender.png");
        let script = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("..")
            .join("scripts")
            .join("blender_scene.py");
        let out = std::process::Command::new("blender")
            .args(["-b", "--factory-startup", "--python"])
            .arg(&script)
            .arg("--")
            .arg(&json)
            .arg("ISS999-E-000001")
            .arg(&png)
            .output()
            .unwrap();
        assert!(
            out.status.success() && png.exists(),
            "blender failed: {}\n{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        if let Ok(keep) = std::env::var("ISSGEO_KEEP_BLENDER") {
            ours.save(Path::new(&keep).join("issgeo.png")).unwrap();
            std::fs::copy(&png, Path::new(&keep).join("blender.png")).unwrap();
        }
        let theirs = image::open(&png).unwrap().to_luma8();
        assert_eq!(theirs.dimensions(), ours.dimensions());
        let mean = |g: &image::GrayImage| {
            g.pixels().map(|p| f64::from(p.0[0])).sum::<f64>() / g.len() as f64
        };
        assert!(mean(&theirs) > 1.0, "the Blender render is black");
        let (a, b) = (brightest_blob(&ours), brightest_blob(&theirs));
        let d = (a.0 - b.0).hypot(a.1 - b.1);
        // 1 % of the width is ~3.5 km on the ground here.
        assert!(
            d < 4.0,
            "brightest blob: issgeo {a:?}, Blender {b:?} ({d:.1} px apart)"
        );
    }

    /// Centre of the brightest 9 × 9 px box, px.
    fn brightest_blob(g: &image::GrayImage) -> (f64, f64) {
        let (w, h) = (g.width() as i64, g.height() as i64);
        let mut best = (0.0, (0.0, 0.0));
        for y in 4..h - 4 {
            for x in 4..w - 4 {
                let mut s = 0.0;
                for dy in -4..=4 {
                    for dx in -4..=4 {
                        s += f64::from(g.get_pixel((x + dx) as u32, (y + dy) as u32).0[0]);
                    }
                }
                if s > best.0 {
                    best = (s, (x as f64 + 0.5, y as f64 + 0.5));
                }
            }
        }
        best.1
    }
}
