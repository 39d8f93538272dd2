//! `geo/mosaic.vrt`: one GDAL virtual mosaic of the accepted rectified
//! frames (`geo/<id>_rect.tif`), and optionally its Cloud-Optimised
//! GeoTIFF `geo/mosaic_cog.tif` (`[export] cog`).
//!
//! Accepted = state `ok`, plus `low_confidence` when `[export]
//! mosaic_low_confidence`; rejected and missing frames are never included.
//! Frames are drawn in ID order, so a later frame covers an earlier one
//! where they overlap.

use std::path::PathBuf;

use crate::pipeline::layout::{Experiment, Frame, FrameState, StatusFile};
use crate::{Error, Result};

/// What [`write_mosaic`] wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct MosaicSummary {
    pub vrt: PathBuf,
    pub cog: Option<PathBuf>,
    /// IDs of the frames in the mosaic, in drawing order.
    pub included: Vec<String>,
    /// Frames left out, with why.
    pub excluded: Vec<(String, String)>,
    /// Accepted frames whose rectified raster GDAL cannot open (also in
    /// `excluded`): (ID, the error naming the file). The pipeline rejects
    /// them.
    pub failed: Vec<(String, String)>,
    /// (west, south, east, north), degrees.
    pub bounds_deg: (f64, f64, f64, f64),
}

/// Whether a frame in `state` goes into the mosaic.
pub fn accepted(state: FrameState, low_confidence_too: bool) -> bool {
    match state {
        FrameState::Ok => true,
        FrameState::LowConfidence => low_confidence_too,
        FrameState::Rejected | FrameState::Missing => false,
    }
}

/// Write the mosaic of an experiment (see the module doc). An accepted
/// frame whose `geo/<id>_rect.tif` GDAL cannot open is left out and named in
/// [`MosaicSummary::failed`]; the others go in. An experiment with no
/// usable accepted rectified frame is an error ([`Error::NoData`]) and
/// leaves any previous mosaic alone.
pub fn write_mosaic(
    exp: &Experiment,
    frames: &[Frame],
    status: &StatusFile,
) -> Result<MosaicSummary> {
    let cfg = &exp.config.export;
    let mut sources = Vec::new();
    let mut included = Vec::new();
    let mut excluded = Vec::new();
    let mut failed = Vec::new();
    for f in frames {
        let id = f.id.to_string();
        let state = status.frames.get(&id).map(|s| s.state);
        let tif = exp.rect_tif(&f.id);
        let why = match state {
            _ if f.photo.is_none() => Some("missing".to_string()),
            None => Some("no status (not processed)".to_string()),
            Some(s) if !accepted(s, cfg.mosaic_low_confidence) => {
                Some(crate::export::scene::state_name(s).to_string())
            }
            _ if !tif.exists() => Some(format!("no {}", tif.display())),
            // A raster GDAL cannot open would fail the whole mosaic.
            _ => match crate::io::mosaic::raster_extent(&tif) {
                Ok(_) => None,
                Err(e) => {
                    let why = format!("mosaic: {e}");
                    failed.push((id.clone(), why.clone()));
                    Some(why)
                }
            },
        };
        match why {
            Some(w) => excluded.push((id, w)),
            None => {
                sources.push(tif);
                included.push(id);
            }
        }
    }
    if sources.is_empty() {
        return Err(Error::no_data(format!(
            "no accepted rectified frame in {} ({} excluded): nothing to mosaic",
            exp.geo_dir().display(),
            excluded.len()
        )));
    }
    let vrt = exp.geo_dir().join("mosaic.vrt");
    let extent = crate::io::mosaic::write_mosaic_vrt(&vrt, &sources)?;
    let cog = if cfg.cog {
        let p = exp.geo_dir().join("mosaic_cog.tif");
        crate::io::mosaic::write_cog(&vrt, &p)?;
        Some(p)
    } else {
        None
    };
    Ok(MosaicSummary {
        vrt,
        cog,
        included,
        excluded,
        failed,
        bounds_deg: extent.bounds(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::layout::FrameStatus;

    #[test]
    fn rejected_and_low_confidence_frames_are_left_out() {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path();
        std::fs::create_dir_all(root.join("raw")).unwrap();
        std::fs::write(root.join("exp.toml"), "[export]\ncog = true\n").unwrap();
        let mut status = StatusFile::default();
        let states = [
            FrameState::Ok,
            FrameState::Rejected,
            FrameState::Ok,
            FrameState::LowConfidence,
        ];
        for (i, st) in states.iter().enumerate() {
            let id = format!("ISS999-E-00000{}", i + 1);
            std::fs::write(root.join("raw").join(format!("{id}.JPG")), b"x").unwrap();
            // Frame i covers lon 10 + i .. 12 + i, lat 49..50.
            let rgba: Vec<u8> = (0..200).flat_map(|_| [50, 50, 50, 255]).collect();
            crate::io::write_geotiff_rgba(
                &root.join("geo").join(format!("{id}_rect.tif")),
                20,
                10,
                &rgba,
                Some([10.0 + i as f64, 0.1, 0.0, 50.0, 0.0, -0.1]),
                Some(4326),
            )
            .unwrap();
            let mut s = FrameStatus::ok("qc");
            s.state = *st;
            status.frames.insert(id, s);
        }
        let exp = Experiment::open(root).unwrap();
        let frames = exp.frames().unwrap();
        let m = write_mosaic(&exp, &frames, &status).unwrap();
        assert_eq!(m.included, ["ISS999-E-000001", "ISS999-E-000003"]);
        assert_eq!(m.excluded.len(), 2);
        assert_eq!(m.excluded[0], ("ISS999-E-000002".into(), "rejected".into()));
        // Extent: frames 1 and 3 = lon 10..14, lat 49..50.
        let (w, s, e, n) = m.bounds_deg;
        assert!(
            (w - 10.0).abs() < 1e-9 && (e - 14.0).abs() < 1e-9,
            "{:?}",
            m.bounds_deg
        );
        assert!(
            (s - 49.0).abs() < 1e-9 && (n - 50.0).abs() < 1e-9,
            "{:?}",
            m.bounds_deg
        );
        // GDAL opens the VRT; the rejected frame's file is not in it.
        let ext = crate::io::mosaic::raster_extent(&m.vrt).unwrap();
        assert_eq!((ext.width, ext.height), (40, 10));
        let xml = std::fs::read_to_string(&m.vrt).unwrap();
        assert!(xml.contains("ISS999-E-000003_rect.tif"), "{xml}");
        assert!(!xml.contains("ISS999-E-000002_rect.tif"), "{xml}");
        assert!(!xml.contains("ISS999-E-000004_rect.tif"), "{xml}");
        assert!(m.cog.as_ref().is_some_and(|p| p.exists()));

        // With low-confidence frames allowed, frame 4 joins.
        std::fs::write(
            root.join("exp.toml"),
            "[export]\nmosaic_low_confidence = true\n",
        )
        .unwrap();
        let exp = Experiment::open(root).unwrap();
        let m = write_mosaic(&exp, &frames, &status).unwrap();
        assert_eq!(m.included.len(), 3);
        assert!((m.bounds_deg.2 - 15.0).abs() < 1e-9);

        assert!(m.failed.is_empty());

        // An accepted frame whose raster is corrupt is left out and named;
        // the others still make the mosaic.
        let corrupt = root.join("geo").join("ISS999-E-000003_rect.tif");
        let good3 = std::fs::read(&corrupt).unwrap();
        std::fs::write(&corrupt, &good3[..100]).unwrap();
        let m = write_mosaic(&exp, &frames, &status).unwrap();
        assert_eq!(m.included, ["ISS999-E-000001", "ISS999-E-000004"]);
        assert_eq!(m.failed.len(), 1, "{:?}", m.failed);
        assert_eq!(m.failed[0].0, "ISS999-E-000003");
        assert!(
            m.failed[0].1.contains("ISS999-E-000003_rect.tif"),
            "{:?}",
            m.failed
        );
        std::fs::write(&corrupt, &good3).unwrap();

        // Nothing accepted: an error, naming the folder.
        let mut none = status.clone();
        for s in none.frames.values_mut() {
            s.state = FrameState::Rejected;
        }
        let e = write_mosaic(&exp, &frames, &none).unwrap_err().to_string();
        assert!(e.contains("nothing to mosaic"), "{e}");
    }
}
