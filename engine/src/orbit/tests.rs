//! Tests of the orbit stage: cross-checks against python `sgp4`, loading,
//! selection, gap limits, physical properties and the ground track.

use std::path::{Path, PathBuf};

use chrono::{DateTime, Duration, NaiveDateTime, TimeZone, Utc};
use glam::DVec3;

use super::*;
use crate::earth::EarthModel;
use crate::testing::{repo_data, shared_data};

fn utc(s: &str) -> DateTime<Utc> {
    DateTime::parse_from_rfc3339(s).unwrap().with_timezone(&Utc)
}

fn tle_eph(l1: &str, l2: &str) -> Ephemeris {
    Ephemeris::from_tle_str(&format!("{l1}\n{l2}\n"), Path::new("inline.tle")).unwrap()
}

/// Fix the checksum of a hand-edited TLE line.
fn with_checksum(line: &str) -> String {
    let c = tle::checksum(line.as_bytes());
    format!("{}{c}", &line[..68])
}

const SLICE_2017: &str = "tle/iss_25544_2017-01-21_2017-02-02_spacetrack.txt";
const QUOTED: &str = "tle/iss_25544_quoted_near_photos.tle";
const OMM_2024: &str = "tle/iss_25544_omm_celestrak_2024-10-19_2024-10-20.json";

// ---------------------------------------------------------------------------
// Cross-check against python sgp4 (an independent implementation: Vallado's
// C++ in the `sgp4` 2.27 wheel, python 3.11.7). The numbers below are the
// output of `engine/src/orbit/sgp4_reference.py` (run as its docstring says);
// its core is
//
//   sat = Satrec.twoline2rv(l1, l2, WGS72)   # OMM: omm.initialize(sat, fields)
//   e, r, v = sat.sgp4(*jday(Y, M, D, h, m, s))            # TEME km, km/s
//   th = gmst(t)  # IAU 1982 series, centuries from exact days since J2000 noon
//   r_ecef = Rz(-th) r ; v_ecef = Rz(-th) v - w x r_ecef, w = 7.292115e-5
//   WGS84 lat/h: fixed-point iteration lat = atan2(z, p (1 - e2 N/(N+h))) to 1e-15 rad
//
// (the script blanks '+' in columns 34/45/54 of the 2017 lines before
// twoline2rv, as the Rust parser does).
// ---------------------------------------------------------------------------

struct Ref {
    pos_teme_m: [f64; 3],
    vel_teme_m_s: [f64; 3],
    pos_ecef_m: [f64; 3],
    vel_ecef_m_s: [f64; 3],
    /// Geodetic lat (deg), lon (deg), height (m) on WGS84.
    wgs84_deg_m: [f64; 3],
    /// Geocentric lat, lon (deg), height (m) over the 6371 km sphere.
    sphere_deg_m: [f64; 3],
}

struct Case {
    what: &'static str,
    /// TLE lines, or None for the OMM fixture set with this epoch.
    tle: Option<(&'static str, &'static str)>,
    omm_epoch: &'static str,
    time: &'static str,
    reference: Ref,
}

fn cases() -> Vec<Case> {
    vec![
        Case {
            what: "2017 Space-Track history 17023.63312707 ('+' signs)",
            tle: Some((
                "1 25544U 98067A   17023.63312707 +.00004251 +00000-0 +71414-4 0  9995",
                "2 25544 051.6447 038.9362 0007650 112.0743 353.1241 15.54132975039278",
            )),
            omm_epoch: "",
            time: "2017-01-24T03:00:00Z",
            reference: Ref {
                pos_teme_m: [5995178.8148, 2541227.1585, -1921291.0798],
                vel_teme_m_s: [-419.1387513, 5204.4656159, 5607.0061191],
                pos_ecef_m: [-5376599.8900, -3673170.0362, -1921291.0798],
                vel_ecef_m_s: [1168.9989377, -4627.6532255, 5607.0061191],
                wgs84_deg_m: [-16.5375707574, -145.6600043517, 412645.0405],
                sphere_deg_m: [-16.4392172975, -145.6600043517, 418062.0785],
            },
        },
        Case {
            what: "2017 Space-Track history 17021.11333109, +4.4 days",
            tle: Some((
                "1 25544U 98067A   17021.11333109  .00003352  00000-0  57922-4 0  9994",
                "2 25544  51.6449  51.4948 0007734 104.2756 293.7357 15.54106490 38886",
            )),
            omm_epoch: "",
            time: "2017-01-25T12:00:00Z",
            reference: Ref {
                pos_teme_m: [-4527339.3746, 1732813.7087, 4727977.3330],
                vel_teme_m_s: [-4876.5988346, -5260.5790461, -2735.2248148],
                pos_ecef_m: [-4015564.3810, -2715637.6532, 4727977.3330],
                vel_ecef_m_s: [1315.7597207, -6718.8390461, -2735.2248148],
                wgs84_deg_m: [44.4650427416, -145.9303775599, 403813.1537],
                sphere_deg_m: [44.2841374049, -145.9303775599, 400500.1900],
            },
        },
        Case {
            what: "quoted 22261.04293564 at ISS067-E-364481",
            tle: Some((
                "1 25544U 98067A   22261.04293564  .00008098  00000-0  14900-3 0  9998",
                "2 25544  51.6433 236.5547 0002449 262.4353 208.9254 15.50138447359588",
            )),
            omm_epoch: "",
            time: "2022-09-17T09:44:49.030Z",
            reference: Ref {
                pos_teme_m: [4632532.9386, 4444172.4480, 2220813.6340],
                vel_teme_m_s: [-2114.8007109, 4942.6764059, -5461.5899290],
                pos_ecef_m: [-971711.1837, -6345613.2525, 2220813.6340],
                vel_ecef_m_s: [4223.1698766, -2564.4367381, -5461.5899290],
                wgs84_deg_m: [19.1946019134, -98.7061396096, 417025.2632],
                sphere_deg_m: [19.0827372658, -98.7061396096, 421867.0951],
            },
        },
        Case {
            what: "quoted 17253.93837963 at ISS053-E-13244",
            tle: Some((
                "1 25544U 98067A   17253.93837963  .00001150  00000-0  24585-4 0  9991",
                "2 25544  51.6444 330.8522 0003796 258.3764  78.6882 15.54163465 75088",
            )),
            omm_epoch: "",
            time: "2017-09-10T01:14:26Z",
            reference: Ref {
                pos_teme_m: [5130960.9746, 1324394.9110, 4229263.3231],
                vel_teme_m_s: [-4341.1628120, 5168.1359104, 3640.1682290],
                pos_ecef_m: [5264088.1118, 608406.7340, 4229263.3231],
                vel_ecef_m_s: [-3547.2231839, 5330.6630873, 3640.1682290],
                wgs84_deg_m: [38.7699455274, 6.5928140642, 410137.6660],
                sphere_deg_m: [38.5935483974, 6.5928140642, 408929.9892],
            },
        },
        Case {
            what: "quoted 12085.20387446 at ISS030-E-184140, +3.45 days",
            tle: Some((
                "1 25544U 98067A   12085.20387446  .00017924  00000-0  22587-3 0  2432",
                "2 25544  51.6423 183.0335 0016084 193.8608 250.6436 15.59550052764921",
            )),
            omm_epoch: "",
            time: "2012-03-28T15:46:41.160Z",
            reference: Ref {
                pos_teme_m: [-5192138.5859, -1878619.6710, 3921106.8846],
                vel_teme_m_s: [4702.5033331, -4506.0591691, 4048.7669558],
                pos_ecef_m: [-4022405.2675, 3782561.4109, 3921106.8846],
                vel_ecef_m_s: [-1618.4611476, -5938.0355843, 4048.7669558],
                wgs84_deg_m: [35.5513938450, 136.7601250785, 401246.8932],
                sphere_deg_m: [35.3803144433, 136.7601250785, 401192.7146],
            },
        },
        Case {
            what: "CelesTrak OMM 2024-10-20T02:29:53.999808 at ISS072-E-118384",
            tle: None,
            omm_epoch: "2024-10-20T02:29:53.999808Z",
            time: "2024-10-20T01:04:10.440Z",
            reference: Ref {
                pos_teme_m: [3176146.0500, 5959052.5077, 741480.6580],
                vel_teme_m_s: [-4535.0216451, 1660.3746745, 5951.3495602],
                pos_ecef_m: [6460752.6405, 1963895.5774, 741480.6580],
                vel_ecef_m_s: [-1886.8166185, 3910.9127397, 5951.3495602],
                wgs84_deg_m: [6.3056289709, 16.9078655495, 415351.1650],
                sphere_deg_m: [6.2663136978, 16.9078655495, 422232.2268],
            },
        },
        Case {
            what: "TLE exported from OMM, 24294.10409722 at ISS072-E-118493",
            tle: Some((
                "1 25544U 98067A   24294.10409722  .00022758  00000-0  40362-3 0  9998",
                "2 25544  51.6402  56.6583 0009426  87.2456 253.3897 15.50099278477917",
            )),
            omm_epoch: "",
            time: "2024-10-20T01:04:30.440Z",
            reference: Ref {
                pos_teme_m: [3084644.5372, 5990739.7124, 860307.9863],
                vel_teme_m_s: [-4614.7405522, 1508.2175045, 5930.8955568],
                pos_ecef_m: [6421494.7949, 2041665.6980, 860307.9863],
                vel_ecef_m_s: [-2038.8190617, 3865.8484904, 5930.8955568],
                wgs84_deg_m: [7.3214147070, 17.6376686791, 415154.2054],
                sphere_deg_m: [7.2758921384, 17.6376686791, 421946.6400],
            },
        },
    ]
}

fn v3(a: [f64; 3]) -> DVec3 {
    DVec3::from_array(a)
}

#[test]
fn matches_python_sgp4_teme_ecef_and_subpoints() {
    let omm = Ephemeris::from_paths(&[repo_data(OMM_2024)]).unwrap();
    let (mut max_teme, mut max_ecef, mut max_vel, mut max_deg, mut max_h) =
        (0f64, 0f64, 0f64, 0f64, 0f64);
    for c in cases() {
        let eph = match c.tle {
            Some((l1, l2)) => tle_eph(l1, l2),
            None => omm.clone(),
        };
        let t = utc(c.time);
        let set = eph.closest(t).unwrap();
        if c.tle.is_none() {
            assert_eq!(set.epoch, utc(c.omm_epoch), "{}", c.what);
        }
        let s = set.state_at(t).unwrap();
        let r = &c.reference;
        let e_teme = (s.pos_teme_m - v3(r.pos_teme_m)).length();
        let e_ecef = (s.pos_ecef_m - v3(r.pos_ecef_m)).length();
        let e_vel = (s.vel_teme_m_s - v3(r.vel_teme_m_s))
            .length()
            .max((s.vel_ecef_m_s - v3(r.vel_ecef_m_s)).length());
        // Position within 1 m, velocity within 1 mm/s.
        assert!(e_teme < 1.0, "{}: TEME position off by {e_teme} m", c.what);
        assert!(e_ecef < 1.0, "{}: ECEF position off by {e_ecef} m", c.what);
        assert!(e_vel < 1e-3, "{}: velocity off by {e_vel} m/s", c.what);
        for (model, want) in [
            (EarthModel::Wgs84, r.wgs84_deg_m),
            (EarthModel::PAPER_SPHERE, r.sphere_deg_m),
        ] {
            let g = s.subpoint(&model);
            let d_lat = (g.lat_deg() - want[0]).abs();
            let d_lon = (g.lon_deg() - want[1]).abs();
            let d_h = (g.height_m - want[2]).abs();
            // Sub-point within 1e-6 degrees (≈ 0.1 m), altitude within 1 m.
            assert!(
                d_lat < 1e-6 && d_lon < 1e-6,
                "{} {model:?}: lat/lon off by {d_lat}/{d_lon} deg",
                c.what
            );
            assert!(d_h < 1.0, "{} {model:?}: altitude off by {d_h} m", c.what);
            max_deg = max_deg.max(d_lat).max(d_lon);
            max_h = max_h.max(d_h);
        }
        max_teme = max_teme.max(e_teme);
        max_ecef = max_ecef.max(e_ecef);
        max_vel = max_vel.max(e_vel);
    }
    eprintln!(
        "python sgp4 cross-check, worst of 7 cases: TEME {max_teme:.2e} m, ECEF {max_ecef:.2e} m, \
         velocity {max_vel:.2e} m/s, sub-point {max_deg:.2e} deg, altitude {max_h:.2e} m"
    );
}

#[test]
fn matches_the_shared_photo_pairing_table() {
    // ../shared/data/iss/photo_tle_pairing.csv: for every photo, the nearest
    // set among all shared TLE/OMM files and its sub-point (python sgp4,
    // WGS72, GMST only, geodetic WGS84), rounded to 0.01° and 0.1 km.
    let (Some(dir), Some(csv)) = (shared_data("tle"), shared_data("iss/photo_tle_pairing.csv"))
    else {
        return;
    };
    let eph = Ephemeris::from_paths(&[dir]).unwrap();
    let text = std::fs::read_to_string(csv).unwrap();
    let mut rows = 0;
    for line in text.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let t = NaiveDateTime::parse_from_str(f[1], "%Y-%m-%dT%H:%M:%S%.f")
            .or_else(|_| NaiveDateTime::parse_from_str(f[1], "%Y-%m-%dT%H:%M:%S"))
            .unwrap()
            .and_utc();
        let gap_days: f64 = f[3].parse().unwrap();
        let (lat, lon, alt_km): (f64, f64, f64) = (
            f[5].parse().unwrap(),
            f[6].parse().unwrap(),
            f[7].parse().unwrap(),
        );
        let s = eph.state_at(t, Duration::days(1000)).unwrap();
        let g = s.subpoint(&EarthModel::Wgs84);
        let what = f[0];
        assert!(
            (s.epoch_gap_s / 86_400.0 - gap_days).abs() < 0.000_51,
            "{what}: gap {}",
            s.epoch_gap_s
        );
        assert!(
            (g.lat_deg() - lat).abs() < 0.005_1,
            "{what}: lat {} vs {lat}",
            g.lat_deg()
        );
        assert!(
            (g.lon_deg() - lon).abs() < 0.005_1,
            "{what}: lon {} vs {lon}",
            g.lon_deg()
        );
        assert!(
            (g.height_m / 1000.0 - alt_km).abs() < 0.051,
            "{what}: alt {}",
            g.height_m
        );
        rows += 1;
    }
    assert_eq!(rows, 59);
}

// ---------------------------------------------------------------------------
// Loading and selection.
// ---------------------------------------------------------------------------

#[test]
fn fixtures_load_with_duplicates_removed_and_sorted() {
    let eph = Ephemeris::from_paths(&[repo_data(SLICE_2017)]).unwrap();
    // 20 entries, two of them exact repeats.
    assert_eq!(eph.len(), 18);
    assert!(eph.sets().windows(2).all(|w| w[0].epoch <= w[1].epoch));
    let (first, last) = eph.span().unwrap();
    assert!(
        (first - utc("2017-01-21T02:43:11.806176Z"))
            .num_microseconds()
            .unwrap()
            .abs()
            < 2
    );
    assert!(
        (last - utc("2017-02-02T22:08:42.562176Z"))
            .num_microseconds()
            .unwrap()
            .abs()
            < 2
    );
    assert!(
        eph.sets()
            .iter()
            .all(|s| s.norad_id == 25544 && s.name.is_none())
    );
    // Line numbers are those of line 1 in the file.
    let s = eph.closest(utc("2017-01-23T15:11:42Z")).unwrap();
    assert_eq!(s.line, 21);
    assert!(s.source.ends_with(SLICE_2017));

    let quoted = Ephemeris::from_paths(&[repo_data(QUOTED)]).unwrap();
    assert_eq!(quoted.len(), 4);
    assert!(
        quoted
            .sets()
            .iter()
            .all(|s| s.name.as_deref() == Some("ISS (ZARYA)"))
    );
    assert_eq!(quoted.sets()[0].line, 2);
}

#[test]
fn closest_epoch_selection() {
    let eph = Ephemeris::from_paths(&[repo_data(SLICE_2017)]).unwrap();
    let sets = eph.sets();
    for w in sets.windows(2) {
        if w[0].epoch == w[1].epoch {
            continue;
        }
        let mid = w[0].epoch + (w[1].epoch - w[0].epoch) / 2;
        let before = mid - Duration::seconds(1);
        let after = mid + Duration::seconds(1);
        assert_eq!(eph.closest(before).unwrap().epoch, w[0].epoch);
        assert_eq!(eph.closest(after).unwrap().epoch, w[1].epoch);
    }
    // Before the first and after the last set.
    assert_eq!(
        eph.closest(utc("2016-12-01T00:00:00Z")).unwrap().epoch,
        sets[0].epoch
    );
    assert_eq!(
        eph.closest(utc("2017-06-01T00:00:00Z")).unwrap().epoch,
        sets[sets.len() - 1].epoch
    );
    // Two different sets share the epoch 17024.54013045: the one listed
    // later in the file (line 25, ndot .00004759) is used.
    let t = utc("2017-01-24T12:57:47Z");
    let s = eph.closest(t).unwrap();
    assert_eq!(s.line, 25);
    assert!((s.elements().mean_motion_dot - 0.000_047_59).abs() < 1e-12);
    // Empty ephemeris.
    let empty = Ephemeris::from_tle_str("\n\n", Path::new("empty.tle")).unwrap();
    assert!(empty.is_empty());
    let e = empty.closest(t).unwrap_err().to_string();
    assert!(e.contains("no element sets"), "{e}");
}

#[test]
fn gap_limit_is_enforced_and_reported() {
    let eph = Ephemeris::from_paths(&[repo_data(QUOTED)]).unwrap();
    // ISS067-E-364481 is 15.3 h before the epoch of 22261.04293564.
    let t = utc("2022-09-17T09:44:49.030Z");
    let s = eph.state_at(t, default_max_gap()).unwrap();
    let epoch = utc("2022-09-18T01:01:49.639296Z");
    assert!((s.tle_epoch - epoch).num_microseconds().unwrap().abs() <= 1);
    assert!((s.epoch_gap_s - (t - epoch).num_milliseconds() as f64 / 1000.0).abs() < 1e-3);
    assert!(s.epoch_gap_s < -15.0 * 3600.0 && s.epoch_gap_s > -15.5 * 3600.0);
    // A tighter limit refuses it, naming time, epoch, gap and limit.
    let e = eph.state_at(t, Duration::hours(12)).unwrap_err();
    assert!(matches!(e, Error::NoData { .. }));
    let m = e.to_string();
    for needle in [
        "2022-09-17T09:44:49.030Z",
        "2022-09-18T01:01:49",
        "0.637 days",
        "0.500 days",
        "later",
        "iss_25544_quoted_near_photos.tle:11",
    ] {
        assert!(m.contains(needle), "{needle:?} not in {m}");
    }
    // Forward gap: the ISS030-E-184140 photo, 3.45 days after 12085.20387446.
    let t = utc("2012-03-28T15:46:41.160Z");
    let e = eph.state_at(t, default_max_gap()).unwrap_err().to_string();
    assert!(
        e.contains("3.454 days") && e.contains("earlier") && e.contains("3.000 days"),
        "{e}"
    );
    let s = eph.state_at(t, max_gap_from_days(4.0).unwrap()).unwrap();
    assert!(
        (s.epoch_gap_s / 86_400.0 - 3.4535).abs() < 1e-3,
        "{}",
        s.epoch_gap_s
    );
    // Invalid limits.
    assert!(eph.state_at(t, Duration::seconds(-1)).is_err());
    assert!(max_gap_from_days(f64::NAN).is_err());
    assert!(max_gap_from_days(-1.0).is_err());
}

#[test]
fn mixed_directory_and_file_errors() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::copy(repo_data(QUOTED), d.join("a.tle")).unwrap();
    std::fs::copy(repo_data(SLICE_2017), d.join("b.TXT")).unwrap();
    std::fs::copy(repo_data(OMM_2024), d.join("c.json")).unwrap();
    std::fs::write(d.join("README.md"), "not a TLE").unwrap();
    std::fs::create_dir(d.join("sub.tle")).unwrap();
    let eph = Ephemeris::from_paths(&[d]).unwrap();
    assert_eq!(eph.len(), 4 + 18 + 3);
    assert!(eph.sets().windows(2).all(|w| w[0].epoch <= w[1].epoch));
    let omm = eph.closest(utc("2024-10-20T01:00:00Z")).unwrap();
    assert!(omm.source.ends_with("c.json"));
    assert_eq!(omm.line, 22);
    // A directory and a file together, the file given twice: duplicates go.
    let eph2 = Ephemeris::from_paths(&[d.to_path_buf(), d.join("a.tle")]).unwrap();
    assert_eq!(eph2.len(), eph.len());

    // A bad checksum names the file and the line.
    let text = std::fs::read_to_string(repo_data(QUOTED)).unwrap();
    let broken = text.replace("15.50138447359588", "15.50138447359589");
    let bad = d.join("bad").join("broken.tle");
    std::fs::create_dir(d.join("bad")).unwrap();
    std::fs::write(&bad, broken).unwrap();
    let e = Ephemeris::from_paths(&[&bad]).unwrap_err().to_string();
    assert!(
        e.contains("broken.tle") && e.contains("line 12") && e.contains("checksum"),
        "{e}"
    );
    let e = Ephemeris::from_paths(&[d.join("bad")])
        .unwrap_err()
        .to_string();
    assert!(e.contains("broken.tle") && e.contains("line 12"), "{e}");

    // OMM with a missing field: file, index and field.
    let json = std::fs::read_to_string(repo_data(OMM_2024)).unwrap();
    let json = json.replacen("\"BSTAR\": 0.00040362,", "", 1);
    let badj = d.join("bad").join("gp.json");
    std::fs::remove_file(&bad).unwrap();
    std::fs::write(&badj, json).unwrap();
    let e = Ephemeris::from_paths(&[&badj]).unwrap_err().to_string();
    assert!(
        e.contains("gp.json") && e.contains("object 1") && e.contains("missing field BSTAR"),
        "{e}"
    );

    // Missing path, empty directory, empty file.
    assert!(matches!(
        Ephemeris::from_paths(&[d.join("nope.tle")]),
        Err(Error::Io { .. })
    ));
    let empty = d.join("empty");
    std::fs::create_dir(&empty).unwrap();
    let e = Ephemeris::from_paths(&[&empty]).unwrap_err().to_string();
    assert!(e.contains("no .tle"), "{e}");
    std::fs::write(empty.join("x.tle"), "\n\n").unwrap();
    let e = Ephemeris::from_paths(&[&empty]).unwrap_err().to_string();
    assert!(e.contains("x.tle") && e.contains("no element sets"), "{e}");
    std::fs::write(empty.join("x.tle"), [0xffu8, 0xfe, 0x31]).unwrap();
    let e = Ephemeris::from_paths(&[&empty]).unwrap_err().to_string();
    assert!(e.contains("UTF-8"), "{e}");
}

#[test]
fn norad_filter_and_one_satellite_rule() {
    let iss = (
        "1 25544U 98067A   17253.93837963  .00001150  00000-0  24585-4 0  9991",
        "2 25544  51.6444 330.8522 0003796 258.3764  78.6882 15.54163465 75088",
    );
    let other1 = with_checksum(&iss.0.replace("25544U", "43205U"));
    let other2 = with_checksum(&iss.1.replace("2 25544", "2 43205"));
    let text = format!("ISS\n{}\n{}\nOTHER\n{other1}\n{other2}\n", iss.0, iss.1);
    let src = Path::new("mixed.tle");
    let sets = tle::parse_tle_text(&text, src).unwrap();
    assert_eq!(sets.len(), 2);
    // Without a filter: one satellite per ephemeris.
    let e = Ephemeris::from_tle_str(&text, src).unwrap_err().to_string();
    assert!(
        e.contains("mixed.tle")
            && e.contains("line 5")
            && e.contains("43205")
            && e.contains("OTHER"),
        "{e}"
    );
    // With the ISS filter the other satellite is an error naming it.
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("mixed.tle");
    std::fs::write(&f, &text).unwrap();
    let opts = LoadOptions {
        norad_id: Some(ISS_NORAD_ID),
    };
    let e = Ephemeris::from_paths_with(&[&f], &opts)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("line 5") && e.contains("NORAD 43205") && e.contains("filter"),
        "{e}"
    );
    // A filter that matches passes.
    let only_iss = format!("{}\n{}\n", iss.0, iss.1);
    std::fs::write(&f, only_iss).unwrap();
    assert_eq!(Ephemeris::from_paths_with(&[&f], &opts).unwrap().len(), 1);
    let e = Ephemeris::from_paths_with(&[&f], &LoadOptions { norad_id: Some(1) }).unwrap_err();
    assert!(e.to_string().contains("NORAD 25544"), "{e}");
}

#[test]
fn shared_tle_files_all_load() {
    let Some(dir) = shared_data("tle") else {
        return;
    };
    let each = [
        ("iss_25544_2017-01-01_2017-06-30_spacetrack.txt", 493),
        ("iss_25544_quoted_near_photo_dates.tle", 29),
        ("iss_25544_omm_celestrak_2024-09-15_2025-03-09.json", 499),
        ("iss_25544_from_omm_2024-09-15_2025-03-09.tle", 499),
    ];
    for (name, entries) in each {
        let eph = Ephemeris::from_paths(&[dir.join(name)]).unwrap();
        // Exact repeats are dropped (the 2017 history repeats 61 sets).
        assert!(
            eph.len() <= entries && eph.len() + 70 >= entries,
            "{name}: {}",
            eph.len()
        );
        assert_eq!(eph.sets()[0].norad_id, ISS_NORAD_ID);
    }
}

// ---------------------------------------------------------------------------
// Physical properties.
// ---------------------------------------------------------------------------

/// Every fixture set, and the shared sets when present.
fn all_sets() -> Vec<ElementSet> {
    let mut paths: Vec<PathBuf> = vec![
        repo_data(SLICE_2017),
        repo_data(QUOTED),
        repo_data(OMM_2024),
    ];
    if let Some(d) = shared_data("tle") {
        paths.push(d);
    }
    let mut out = Vec::new();
    for p in paths {
        out.extend(Ephemeris::from_paths(&[p]).unwrap().sets().iter().cloned());
    }
    out
}

/// Whether a set looks fitted across a reboost or avoidance burn: the ISS's
/// ordinary BSTAR is positive (1e-5 … 2e-3); the burn-affected sets of the
/// shared OMM history have BSTAR from −3.7e-4 down to −0.114, and the worst
/// predict 107–468 km three days later.
fn manoeuvre_affected(s: &ElementSet) -> bool {
    let b = s.elements().drag_term;
    !(0.0..1e-2).contains(&b)
}

#[test]
fn altitude_and_speed_are_those_of_the_iss() {
    let sets: Vec<ElementSet> = all_sets()
        .into_iter()
        .filter(|s| !manoeuvre_affected(s))
        .collect();
    assert!(sets.len() >= 20);
    let (mut lo_sph, mut hi_sph, mut lo_wgs, mut hi_wgs) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    let (mut lo_v, mut hi_v) = (f64::MAX, f64::MIN);
    for s in &sets {
        // Up to the default gap limit either side of the epoch, off the orbit's phase.
        for m in [-4320i64, -1803, -421, 0, 307, 1447, 2999, 4320] {
            let t = s.epoch + Duration::minutes(m);
            let st = s.state_at(t).unwrap();
            let sph_km = st.subpoint(&EarthModel::PAPER_SPHERE).height_m / 1000.0;
            let wgs_km = st.subpoint(&EarthModel::Wgs84).height_m / 1000.0;
            let speed_km_s = st.vel_teme_m_s.length() / 1000.0;
            // Above the 6371 km sphere 370–440 km. Geodetic heights run up to
            // ~6 km higher: at the ISS's 51.6° turning latitudes the ellipsoid
            // lies ~7 km inside the mean sphere.
            assert!(
                (370.0..=440.0).contains(&sph_km),
                "{} at {t}: altitude {sph_km} km (sphere)",
                s.origin()
            );
            assert!(
                (370.0..=446.0).contains(&wgs_km),
                "{} at {t}: altitude {wgs_km} km (WGS84)",
                s.origin()
            );
            assert!(
                (7.6..=7.7).contains(&speed_km_s),
                "{} at {t}: speed {speed_km_s} km/s",
                s.origin()
            );
            (lo_sph, hi_sph, lo_wgs, hi_wgs) = (
                lo_sph.min(sph_km),
                hi_sph.max(sph_km),
                lo_wgs.min(wgs_km),
                hi_wgs.max(wgs_km),
            );
            (lo_v, hi_v) = (lo_v.min(speed_km_s), hi_v.max(speed_km_s));
        }
    }
    eprintln!(
        "{} sets, +-3 d: altitude {lo_sph:.1}-{hi_sph:.1} km (sphere), {lo_wgs:.1}-{hi_wgs:.1} km (WGS84), speed {lo_v:.4}-{hi_v:.4} km/s",
        sets.len()
    );
}

/// Fourth-order central difference of `f` at `t` with step `h_s` seconds:
/// truncation error h⁴/30·|f⁽⁵⁾| ≈ 1e-7 m/s for the ISS at h = 4 s; a long
/// step keeps the ≈1e-11 rad rounding noise of GMST small.
fn derivative(f: impl Fn(DateTime<Utc>) -> DVec3, t: DateTime<Utc>, h_s: f64) -> DVec3 {
    let h = Duration::nanoseconds((h_s * 1e9) as i64);
    (f(t - h * 2) - f(t + h * 2) + (f(t + h) - f(t - h)) * 8.0) / (12.0 * h_s)
}

#[test]
fn ecef_velocity_is_the_derivative_of_ecef_position() {
    let (mut worst, mut worst_frame) = (0f64, 0f64);
    for s in all_sets().iter().step_by(7) {
        for k in 0..4 {
            let t = s.epoch + Duration::minutes(37 * k - 50);
            let m = s.state_at(t).unwrap();
            let fd_ecef = derivative(|u| s.state_at(u).unwrap().pos_ecef_m, t, 4.0);
            let fd_teme = derivative(|u| s.state_at(u).unwrap().pos_teme_m, t, 4.0);
            let res_ecef = fd_ecef - m.vel_ecef_m_s;
            // SGP4's own velocity is not exactly the derivative of its
            // position (python sgp4 shows the same, see below); rotating that
            // TEME residual into ECEF leaves what the frame change adds.
            let (res_teme_rotated, _) = teme_to_ecef(fd_teme - m.vel_teme_m_s, DVec3::ZERO, t);
            worst = worst.max(res_ecef.length());
            worst_frame = worst_frame.max((res_ecef - res_teme_rotated).length());
        }
    }
    eprintln!(
        "finite differences (4th order, h = 4 s): |fd(r_ecef) - v_ecef| <= {worst:.2e} m/s, \
         of which the TEME->ECEF change {worst_frame:.2e} m/s"
    );
    // The frame change: ω mismatch (6e-5 m/s) plus GMST rounding noise.
    assert!(worst_frame < 2e-4, "{worst_frame} m/s");
    // SGP4 itself: in python sgp4 2.27, for 22261.04293564 at 200 times over
    // ±50 h, max |(r(t+h) − r(t−h))/2h − v| = 0.0216 m/s (h = 0.1 s):
    //   s = Satrec.twoline2rv(l1, l2, WGS72); s.sgp4_tsince(tm ± h/60) ...
    assert!(worst < 0.05, "{worst} m/s");
}

// ---------------------------------------------------------------------------
// Ground track.
// ---------------------------------------------------------------------------

#[test]
fn ground_track_is_inclusive_and_uses_the_closest_set_per_point() {
    let eph = Ephemeris::from_paths(&[repo_data(SLICE_2017)]).unwrap();
    let sets = eph.sets();
    // Across the midpoint between two consecutive sets with different epochs.
    let (a, b) = (&sets[4], &sets[5]);
    assert!(a.epoch < b.epoch);
    let mid = a.epoch + (b.epoch - a.epoch) / 2;
    let start = mid - Duration::seconds(50);
    let end = mid + Duration::seconds(50);
    let step = Duration::seconds(10);
    let earth = EarthModel::Wgs84;
    let track = ground_track(&eph, start, end, step, &earth, default_max_gap()).unwrap();
    assert_eq!(track.len(), 11);
    assert_eq!(track[0].time, start);
    assert_eq!(track[10].time, end);
    for p in &track {
        let set = if p.time < mid { a } else { b };
        let g = set.state_at(p.time).unwrap().subpoint(&earth);
        assert_eq!(
            (p.lat_rad, p.lon_rad, p.alt_m),
            (g.lat_rad, g.lon_rad, g.height_m)
        );
    }
    // Consecutive points 10 s apart are ~72 km apart on the ground (7.2 km/s relative to the Earth).
    let d = crate::earth::haversine_m(
        track[0].lat_rad,
        track[0].lon_rad,
        track[1].lat_rad,
        track[1].lon_rad,
    );
    assert!((60_000.0..80_000.0).contains(&d), "{d}");
    // End not on the grid: last point is the last one before it.
    let t2 = ground_track(
        &eph,
        start,
        start + Duration::seconds(25),
        step,
        &earth,
        default_max_gap(),
    )
    .unwrap();
    assert_eq!(t2.len(), 3);
    // Single point, and errors.
    assert_eq!(
        ground_track(&eph, start, start, step, &earth, default_max_gap())
            .unwrap()
            .len(),
        1
    );
    assert!(matches!(
        ground_track(
            &eph,
            start,
            end,
            Duration::zero(),
            &earth,
            default_max_gap()
        ),
        Err(Error::Parameter { .. })
    ));
    assert!(ground_track(&eph, end, start, step, &earth, default_max_gap()).is_err());
    assert!(matches!(
        ground_track(
            &eph,
            start,
            start + Duration::days(3650),
            Duration::milliseconds(1),
            &earth,
            default_max_gap()
        ),
        Err(Error::Limits { .. })
    ));
    // A track that runs beyond the gap limit fails and says why.
    let e = ground_track(
        &eph,
        sets[17].epoch,
        sets[17].epoch + Duration::days(4),
        Duration::hours(6),
        &earth,
        default_max_gap(),
    )
    .unwrap_err();
    assert!(matches!(e, Error::NoData { .. }), "{e}");
}

#[test]
fn track_csv_round_trip_and_atomic_write() {
    let eph = Ephemeris::from_paths(&[repo_data(QUOTED)]).unwrap();
    let t0 = Utc.with_ymd_and_hms(2022, 9, 17, 9, 44, 0).unwrap();
    let track = ground_track(
        &eph,
        t0,
        t0 + Duration::minutes(2),
        Duration::milliseconds(1500),
        &EarthModel::Wgs84,
        default_max_gap(),
    )
    .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("track.csv");
    write_track_csv(&path, &track).unwrap();
    assert!(!dir.path().join("track.csv.tmp").exists());
    let text = std::fs::read_to_string(&path).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some("time_utc,lat_deg,lon_deg,alt_km,vx_ecef_m_s,vy_ecef_m_s,vz_ecef_m_s")
    );
    let rows: Vec<&str> = lines.collect();
    assert_eq!(rows.len(), track.len());
    assert_eq!(track.len(), 81);
    assert!(
        rows[1].starts_with("2022-09-17T09:44:01.500Z,"),
        "{}",
        rows[1]
    );
    for (row, p) in rows.iter().zip(&track) {
        let f: Vec<&str> = row.split(',').collect();
        assert_eq!(f.len(), 7);
        assert_eq!(utc(f[0]), p.time);
        let lat: f64 = f[1].parse().unwrap();
        let lon: f64 = f[2].parse().unwrap();
        let alt_km: f64 = f[3].parse().unwrap();
        let vx: f64 = f[4].parse().unwrap();
        // Printed to 1e-8 deg, 1 mm and 0.1 mm/s.
        assert!((lat - p.lat_rad.to_degrees()).abs() <= 0.6e-8);
        assert!((lon - p.lon_rad.to_degrees()).abs() <= 0.6e-8);
        assert!((alt_km * 1000.0 - p.alt_m).abs() <= 0.6e-3);
        assert!((vx - p.vel_ecef_m_s.x).abs() <= 0.6e-4);
    }
    // Overwriting works; a path in a missing directory is an error naming it.
    write_track_csv(&path, &track[..2]).unwrap();
    assert_eq!(std::fs::read_to_string(&path).unwrap().lines().count(), 3);
    let e = write_track_csv(&dir.path().join("no/such/track.csv"), &track)
        .unwrap_err()
        .to_string();
    assert!(e.contains("track.csv.tmp"), "{e}");
}

// ---------------------------------------------------------------------------
// Robustness: no input line makes the loader panic.
// ---------------------------------------------------------------------------

#[test]
fn single_character_corruptions_are_errors_not_panics() {
    let l1 = "1 25544U 98067A   17023.63312707 +.00004251 +00000-0 +71414-4 0  9995";
    let l2 = "2 25544 051.6447 038.9362 0007650 112.0743 353.1241 15.54132975039278";
    let mut accepted = 0;
    let mut rejected = 0;
    for which in 0..2 {
        for col in 0..69 {
            for ch in [b' ', b'.', b'-', b'+', b'x', b'0', b'9', b'A'] {
                let mut lines = [l1.as_bytes().to_vec(), l2.as_bytes().to_vec()];
                lines[which][col] = ch;
                // Make the checksum right so the field checks and the crate are reached.
                if col != 68 {
                    lines[which][68] = b'0' + tle::checksum(&lines[which]) as u8;
                }
                let text = format!(
                    "{}\n{}\n",
                    String::from_utf8_lossy(&lines[0]),
                    String::from_utf8_lossy(&lines[1])
                );
                match Ephemeris::from_tle_str(&text, Path::new("corrupt.tle")) {
                    Ok(e) => {
                        // Whatever was accepted must propagate to finite numbers or fail cleanly.
                        if let Ok(s) = e.sets()[0].state_at(e.sets()[0].epoch) {
                            assert!(s.pos_ecef_m.is_finite(), "{text} {s:?}");
                        }
                        accepted += 1;
                    }
                    Err(err) => {
                        let m = err.to_string();
                        assert!(m.contains("corrupt.tle") && m.contains("line "), "{m}");
                        rejected += 1;
                    }
                }
            }
        }
    }
    assert!(
        accepted > 100 && rejected > 300,
        "{accepted} accepted, {rejected} rejected"
    );
}

#[test]
fn epoch_day_beyond_the_year_is_reported_with_the_line() {
    // Day 366 of 2017 (not a leap year): passes the field checks, the
    // sgp4 crate refuses the date.
    let l1 = with_checksum("1 25544U 98067A   17366.10660880  .00001073  00000-0  23630-4 0  9997");
    let l2 = "2 25544  51.6423 151.2131 0007045  39.8224 315.5565 15.53964187 35761";
    let e = Ephemeris::from_tle_str(&format!("X\n{l1}\n{l2}\n"), Path::new("y.tle"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("y.tle") && e.contains("line 2") && e.contains("rejected"),
        "{e}"
    );
}
