//! The experiment folder (DESIGN §2): where every stage reads and writes,
//! which photos make the timelapse, and the per-frame status file.
//!
//! ```text
//! exp.toml  raw/  orientation.json  clock.json  track.csv  status.json
//! sim/<id>_sim.png   gcps/<id>.points  gcps/<id>_matches.csv  gcps/<id>_camera.json
//! geo/<id>_rect.tif  geo/<id>.vrt  geo/<id>_pixel_mapping.csv  geo/<id>_compare.png
//! ```

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::config::ExperimentConfig;
use crate::{Error, Result};

/// A photo ID `<MISSION>-E-<number>` (e.g. ISS067-E-364481).
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct FrameId {
    pub mission: String,
    pub number: u64,
    /// The number as written in the file name (zero padding kept).
    pub digits: String,
}

impl FrameId {
    /// Parse a file stem such as `ISS067-E-364481`; `None` for other names.
    pub fn parse(stem: &str) -> Option<FrameId> {
        let (mission, digits) = stem.rsplit_once("-E-")?;
        if mission.is_empty()
            || digits.is_empty()
            || !digits.bytes().all(|b| b.is_ascii_digit())
            || digits.len() > 12
        {
            return None;
        }
        Some(FrameId {
            mission: mission.to_string(),
            number: digits.parse().ok()?,
            digits: digits.to_string(),
        })
    }
}

impl std::fmt::Display for FrameId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}-E-{}", self.mission, self.digits)
    }
}

/// One frame of the timelapse: its ID and photo (None when missing).
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    pub id: FrameId,
    pub photo: Option<PathBuf>,
}

/// An experiment folder and its configuration.
#[derive(Clone, Debug)]
pub struct Experiment {
    pub root: PathBuf,
    pub config_path: PathBuf,
    pub config: ExperimentConfig,
}

impl Experiment {
    /// Open `exp.toml` (or a folder containing one).
    pub fn open(path: &Path) -> Result<Experiment> {
        let config_path = if path.is_dir() {
            path.join("exp.toml")
        } else {
            path.to_path_buf()
        };
        let config = ExperimentConfig::load(&config_path)?;
        let root = config_path
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .map(Path::to_path_buf)
            .unwrap_or_else(|| PathBuf::from("."));
        Ok(Experiment {
            root,
            config_path,
            config,
        })
    }

    /// A path of the experiment (relative paths are relative to its folder).
    pub fn resolve(&self, p: &Path) -> PathBuf {
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            self.root.join(p)
        }
    }

    pub fn raw_dir(&self) -> PathBuf {
        self.resolve(&self.config.experiment.raw_dir)
    }
    pub fn orientation_json(&self) -> PathBuf {
        self.root.join("orientation.json")
    }
    pub fn clock_json(&self) -> PathBuf {
        self.root.join("clock.json")
    }
    pub fn track_csv(&self) -> PathBuf {
        self.root.join("track.csv")
    }
    pub fn status_json(&self) -> PathBuf {
        self.root.join("status.json")
    }
    /// The orient stage's record of a frame's pointing.
    pub fn frame_pointing_json(&self, id: &FrameId) -> PathBuf {
        self.root.join("orient").join(format!("{id}.json"))
    }
    pub fn sim_png(&self, id: &FrameId) -> PathBuf {
        self.root.join("sim").join(format!("{id}_sim.png"))
    }
    /// The camera that made `sim/<id>_sim.png`.
    pub fn sim_camera_json(&self, id: &FrameId) -> PathBuf {
        self.root.join("sim").join(format!("{id}_sim.json"))
    }
    pub fn points(&self, id: &FrameId) -> PathBuf {
        self.root.join("gcps").join(format!("{id}.points"))
    }
    pub fn matches_csv(&self, id: &FrameId) -> PathBuf {
        self.root.join("gcps").join(format!("{id}_matches.csv"))
    }
    pub fn camera_json(&self, id: &FrameId) -> PathBuf {
        self.root.join("gcps").join(format!("{id}_camera.json"))
    }
    pub fn geo_dir(&self) -> PathBuf {
        self.root.join("geo")
    }
    pub fn rect_tif(&self, id: &FrameId) -> PathBuf {
        self.geo_dir().join(format!("{id}_rect.tif"))
    }

    /// The frames of the timelapse, in ID order: every photo in `raw/`
    /// whose ID matches the mission and range, plus a frame without photo
    /// for each number missing inside `[first, last]` (or inside the span of
    /// the photos found when the range is open).
    pub fn frames(&self) -> Result<Vec<Frame>> {
        let dir = self.raw_dir();
        let rd = std::fs::read_dir(&dir).map_err(|e| Error::io(&dir, e))?;
        let e = &self.config.experiment;
        let mut found: BTreeMap<u64, Frame> = BTreeMap::new();
        for entry in rd {
            let path = entry.map_err(|e| Error::io(&dir, e))?.path();
            let ext = path
                .extension()
                .and_then(|s| s.to_str())
                .map(|s| s.to_ascii_lowercase());
            if !matches!(ext.as_deref(), Some("jpg" | "jpeg")) {
                continue;
            }
            let Some(id) = path
                .file_stem()
                .and_then(|s| s.to_str())
                .and_then(FrameId::parse)
            else {
                continue;
            };
            if !e.mission.is_empty() && !id.mission.eq_ignore_ascii_case(&e.mission) {
                continue;
            }
            if (e.first != 0 && id.number < e.first) || (e.last != 0 && id.number > e.last) {
                continue;
            }
            if let Some(prev) = found.get(&id.number) {
                return Err(Error::param(
                    "experiment.raw_dir",
                    format!(
                        "two photos for frame {}: {} and {}",
                        id.number,
                        prev.photo.as_deref().unwrap_or(Path::new("?")).display(),
                        path.display()
                    ),
                ));
            }
            found.insert(
                id.number,
                Frame {
                    id,
                    photo: Some(path),
                },
            );
        }
        let (Some(&lo), Some(&hi)) = (found.keys().next(), found.keys().next_back()) else {
            return Err(Error::no_data(format!(
                "no photo named <MISSION>-E-<number>.JPG{} in {}",
                if e.mission.is_empty() {
                    String::new()
                } else {
                    format!(" for mission {} in [{}, {}]", e.mission, e.first, e.last)
                },
                dir.display()
            )));
        };
        let lo = if e.first != 0 { e.first } else { lo };
        let hi = if e.last != 0 { e.last } else { hi };
        if hi - lo > 1_000_000 {
            return Err(Error::Limits {
                message: format!("frame range {lo}..{hi} has more than 1,000,000 frames"),
            });
        }
        // A template for the IDs of missing frames: the first photo's.
        let template = found.values().next().map(|f| f.id.clone());
        let mut out = Vec::new();
        for n in lo..=hi {
            match found.remove(&n) {
                Some(f) => out.push(f),
                None => {
                    let t = template.as_ref();
                    let width = t.map_or(0, |t| t.digits.len());
                    out.push(Frame {
                        id: FrameId {
                            mission: t.map_or_else(|| e.mission.clone(), |t| t.mission.clone()),
                            number: n,
                            digits: format!("{n:0width$}"),
                        },
                        photo: None,
                    })
                }
            }
        }
        Ok(out)
    }
}

/// Outcome of a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FrameState {
    Ok,
    LowConfidence,
    Rejected,
    Missing,
}

/// A frame's status after the last stage that touched it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrameStatus {
    pub state: FrameState,
    /// The last stage run on the frame.
    pub stage: String,
    /// Why the frame is not `ok`.
    pub reason: Option<String>,
    /// Numbers worth a look (matches, inliers, GCPs, residuals…). NaN and
    /// ±inf (an NCC over a dark reference, say) are written as the strings
    /// "NaN", "inf", "-inf": JSON has no such numbers, and serde_json would
    /// write `null` and then refuse to read it back.
    #[serde(with = "metric_json")]
    pub metrics: BTreeMap<String, f64>,
}

/// The JSON form of [`FrameStatus::metrics`]. Finite values are plain
/// numbers; they come back bit for bit because the workspace builds
/// serde_json with `float_roundtrip` (`status.json` is loaded and saved by
/// every stage, so an ulp lost on reading would change the file on a rerun).
pub mod metric_json {
    use std::collections::BTreeMap;

    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    #[derive(Serialize)]
    #[serde(untagged)]
    enum Out {
        Num(f64),
        Text(&'static str),
    }

    pub fn serialize<S: Serializer>(m: &BTreeMap<String, f64>, s: S) -> Result<S::Ok, S::Error> {
        let out: BTreeMap<&str, Out> = m
            .iter()
            .map(|(k, &v)| {
                let o = if v.is_nan() {
                    Out::Text("NaN")
                } else if v == f64::INFINITY {
                    Out::Text("inf")
                } else if v == f64::NEG_INFINITY {
                    Out::Text("-inf")
                } else {
                    Out::Num(v)
                };
                (k.as_str(), o)
            })
            .collect();
        out.serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<BTreeMap<String, f64>, D::Error> {
        let raw = BTreeMap::<String, serde_json::Value>::deserialize(d)?;
        raw.into_iter()
            .map(|(k, v)| {
                let x = match &v {
                    serde_json::Value::Number(n) => n.as_f64(),
                    // Files written before non-finite values were spelt out.
                    serde_json::Value::Null => Some(f64::NAN),
                    serde_json::Value::String(t) => match t.as_str() {
                        "NaN" => Some(f64::NAN),
                        "inf" => Some(f64::INFINITY),
                        "-inf" => Some(f64::NEG_INFINITY),
                        _ => None,
                    },
                    _ => None,
                };
                x.map(|x| (k.clone(), x)).ok_or_else(|| {
                    serde::de::Error::custom(format!("metric {k}: {v} is not a number"))
                })
            })
            .collect()
    }
}

impl FrameStatus {
    pub fn ok(stage: &str) -> FrameStatus {
        FrameStatus {
            state: FrameState::Ok,
            stage: stage.into(),
            reason: None,
            metrics: BTreeMap::new(),
        }
    }
    pub fn rejected(stage: &str, reason: impl Into<String>) -> FrameStatus {
        FrameStatus {
            state: FrameState::Rejected,
            stage: stage.into(),
            reason: Some(reason.into()),
            metrics: BTreeMap::new(),
        }
    }
    pub fn with(mut self, key: &str, value: f64) -> FrameStatus {
        self.metrics.insert(key.into(), value);
        self
    }
}

/// Order of the stages (for [`StatusFile::usable_for`]).
pub fn stage_rank(stage: &str) -> u8 {
    match stage {
        "discover" => 0,
        "orient" => 1,
        "simulate" => 2,
        "match" => 3,
        "georef" => 4,
        "refine" => 5,
        "qc" => 6,
        // The products (scene, mosaic, report) reject a frame whose files
        // they cannot use; a rerun redoes it from the first stage on.
        "scene" | "mosaic" | "report" => 7,
        _ => 7,
    }
}

/// `status.json`: frame ID → status.
///
/// Opened with [`StatusFile::open`], every [`StatusFile::set`] is saved at
/// once, merged under a lock into what is on disk: an interrupted run keeps
/// the status of every frame it finished, and runs on disjoint slices of
/// the timelapse (`--frames`, e.g. a Slurm job array) may share the file.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StatusFile {
    pub frames: BTreeMap<String, FrameStatus>,
    /// Where [`StatusFile::set`] saves (None: in memory only).
    #[serde(skip)]
    autosave: Option<PathBuf>,
    /// Frames set since the last save (only these are merged into the file).
    #[serde(skip)]
    dirty: std::collections::BTreeSet<String>,
}

impl StatusFile {
    /// The file at `path`, or an empty one when it does not exist.
    pub fn load(path: &Path) -> Result<StatusFile> {
        match std::fs::read_to_string(path) {
            Ok(t) => serde_json::from_str(&t).map_err(|e| Error::decode(path, e.to_string())),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(StatusFile::default()),
            Err(e) => Err(Error::io(path, e)),
        }
    }
    /// [`StatusFile::load`], then save every later [`StatusFile::set`] to `path`.
    pub fn open(path: &Path) -> Result<StatusFile> {
        let mut s = StatusFile::load(path)?;
        s.autosave = Some(path.to_path_buf());
        Ok(s)
    }

    /// Record a frame's status (and save it when opened with [`StatusFile::open`]).
    pub fn set(&mut self, id: &FrameId, s: FrameStatus) -> Result<()> {
        let key = id.to_string();
        self.frames.insert(key.clone(), s);
        self.dirty.insert(key);
        match self.autosave.clone() {
            Some(p) => self.save(&p),
            None => Ok(()),
        }
    }

    /// Whether the frame's recorded status comes from `stage` or a later
    /// stage and is usable: a stage may then trust its complete outputs and
    /// skip the frame. Without such a record (e.g. a run killed between an
    /// output and its status) the frame is redone.
    pub fn done_at(&self, id: &FrameId, stage: &str) -> bool {
        self.frames.get(&id.to_string()).is_some_and(|s| {
            matches!(s.state, FrameState::Ok | FrameState::LowConfidence)
                && stage_rank(&s.stage) >= stage_rank(stage)
        })
    }

    /// Merge the frames set since the last save (all frames, when not
    /// opened with [`StatusFile::open`]) into the file at `path` (other
    /// frames on disk are kept), under an exclusive lock on
    /// `<path>.lock`, written atomically.
    pub fn save(&mut self, path: &Path) -> Result<()> {
        let lock_path = path.with_extension("json.lock");
        let lock = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&lock_path)
            .map_err(|e| Error::io(&lock_path, e))?;
        lock.lock().map_err(|e| Error::io(&lock_path, e))?;
        let mut on_disk = StatusFile::load(path)?;
        if self.autosave.is_some() {
            for k in &self.dirty {
                if let Some(s) = self.frames.get(k) {
                    on_disk.frames.insert(k.clone(), s.clone());
                }
            }
        } else {
            // Not opened for autosave (built in memory or `load`ed): every
            // frame it holds is written.
            on_disk
                .frames
                .extend(self.frames.iter().map(|(k, v)| (k.clone(), v.clone())));
        }
        let text = serde_json::to_string_pretty(&on_disk)
            .map_err(|e| Error::param("status.json", e.to_string()))?;
        crate::io::write_bytes_atomic(path, text.as_bytes())?;
        self.dirty.clear();
        // The lock is released when `lock` is dropped.
        Ok(())
    }
    /// Whether stage `stage` should process a frame: it has no status, is
    /// ok or low-confidence, or was rejected by this stage or a later one
    /// (a rerun retries what it refused itself, e.g. after a `.points` file
    /// was fixed), but not when an earlier stage rejected it or it is missing.
    pub fn usable_for(&self, id: &FrameId, stage: &str) -> bool {
        match self.frames.get(&id.to_string()) {
            None => true,
            Some(s) => match s.state {
                FrameState::Ok | FrameState::LowConfidence => true,
                FrameState::Missing => false,
                FrameState::Rejected => stage_rank(&s.stage) >= stage_rank(stage),
            },
        }
    }

    /// Whether a frame may go on to later stages.
    pub fn usable(&self, id: &FrameId) -> bool {
        self.frames
            .get(&id.to_string())
            .is_none_or(|s| matches!(s.state, FrameState::Ok | FrameState::LowConfidence))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_ids() {
        let id = FrameId::parse("ISS067-E-364481").unwrap();
        assert_eq!((id.mission.as_str(), id.number), ("ISS067", 364481));
        assert_eq!(id.to_string(), "ISS067-E-364481");
        assert_eq!(
            FrameId::parse("ISS053-E-013244").unwrap().to_string(),
            "ISS053-E-013244"
        );
        for bad in [
            "ISS067-E-",
            "-E-12",
            "ISS067-E-12a",
            "photo",
            "ISS067-E-1234567890123",
        ] {
            assert!(FrameId::parse(bad).is_none(), "{bad}");
        }
    }

    #[test]
    fn frames_with_a_gap_and_strangers() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir(dir.path().join("raw")).unwrap();
        for n in [
            "ISS067-E-000010.JPG",
            "ISS067-E-000011.jpg",
            "ISS067-E-000013.JPG",
        ] {
            std::fs::write(dir.path().join("raw").join(n), b"x").unwrap();
        }
        // Other missions, other extensions, out-of-range numbers are ignored.
        for n in [
            "ISS066-E-000012.JPG",
            "ISS067-E-000012.txt",
            "ISS067-E-000099.JPG",
            "notes.JPG",
        ] {
            std::fs::write(dir.path().join("raw").join(n), b"x").unwrap();
        }
        std::fs::write(
            dir.path().join("exp.toml"),
            "[experiment]\nmission = \"ISS067\"\nfirst = 10\nlast = 14\n",
        )
        .unwrap();
        let exp = Experiment::open(dir.path()).unwrap();
        let f = exp.frames().unwrap();
        let ids: Vec<String> = f.iter().map(|f| f.id.to_string()).collect();
        assert_eq!(
            ids,
            [
                "ISS067-E-000010",
                "ISS067-E-000011",
                "ISS067-E-000012",
                "ISS067-E-000013",
                "ISS067-E-000014"
            ]
        );
        let missing: Vec<bool> = f.iter().map(|f| f.photo.is_none()).collect();
        assert_eq!(missing, [false, false, true, false, true]);
    }

    #[test]
    fn no_photos_is_a_clear_error() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir(dir.path().join("raw")).unwrap();
        std::fs::write(dir.path().join("exp.toml"), "").unwrap();
        let e = Experiment::open(dir.path())
            .unwrap()
            .frames()
            .unwrap_err()
            .to_string();
        assert!(e.contains("no photo") && e.contains("raw"), "{e}");
        let e = Experiment::open(&dir.path().join("nope.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("nope.toml"), "{e}");
    }

    #[test]
    fn status_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("status.json");
        assert_eq!(StatusFile::load(&p).unwrap(), StatusFile::default());
        let mut s = StatusFile::default();
        s.frames.insert(
            "ISS067-E-1".into(),
            FrameStatus::rejected("match", "0 matches").with("matches", 0.0),
        );
        s.save(&p).unwrap();
        let back = StatusFile::load(&p).unwrap();
        assert_eq!(back, s);
        assert!(!back.usable(&FrameId::parse("ISS067-E-1").unwrap()));
        assert!(back.usable(&FrameId::parse("ISS067-E-2").unwrap()));
        // A stage retries what it rejected itself, not what an earlier one did.
        let one = FrameId::parse("ISS067-E-1").unwrap();
        assert!(back.usable_for(&one, "match") && back.usable_for(&one, "simulate"));
        assert!(!back.usable_for(&one, "georef"));
    }

    #[test]
    fn metrics_survive_save_and_load_bit_for_bit() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("status.json");
        let id = FrameId::parse("ISS067-E-1").unwrap();
        // A value serde_json's default float parser reads back one ulp off
        // (exact with `float_roundtrip`), a NaN (no NCC: the reference was
        // dark) and infinities.
        let awkward = f64::from_bits(0x409c_8a3c_484e_7ac3);
        let mut s = StatusFile::open(&p).unwrap();
        let st = FrameStatus::ok("georef")
            .with("gsd_m", awkward)
            .with("ncc_viirs", f64::NAN)
            .with("big", f64::INFINITY)
            .with("small", f64::NEG_INFINITY);
        s.set(&id, st).unwrap();
        let once = std::fs::read(&p).unwrap();
        let back = StatusFile::load(&p).unwrap();
        let m = &back.frames["ISS067-E-1"].metrics;
        assert!(m["ncc_viirs"].is_nan());
        assert_eq!(m["big"], f64::INFINITY);
        assert_eq!(m["small"], f64::NEG_INFINITY);
        assert_eq!(m["gsd_m"].to_bits(), awkward.to_bits());
        // Loading and saving again changes no byte.
        let mut again = StatusFile::open(&p).unwrap();
        let rec = again.frames["ISS067-E-1"].clone();
        again.set(&id, rec).unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), once);
    }
}
