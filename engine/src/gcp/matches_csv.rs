//! `<id>_matches.csv`: every match with the pixel model's prediction, for
//! diagnosing a frame (which matches the matcher's RANSAC kept, which the
//! model's clipping kept, and how far each is from the model).
//!
//! Columns: `photo_x,photo_y,render_x,render_y,score,inlier,model_x,model_y,
//! model_residual_px,model_used`. Pixels are full-size, +0.5 centre
//! convention; `inlier` is the matcher's RANSAC flag (1/0); `model_x/y` is
//! the render pixel the model predicts for the photo pixel and
//! `model_residual_px` its distance to `render_x/y`; `model_used` is 1 when
//! the model's fit used the match. The model columns are empty when no
//! model was fitted.

use std::fmt::Write as _;
use std::path::Path;

use super::model::PixelModel;
use crate::Result;
use crate::matcher::Match;

/// The header line (without the newline).
pub const HEADER: &str =
    "photo_x,photo_y,render_x,render_y,score,inlier,model_x,model_y,model_residual_px,model_used";

/// The CSV text. `used[i]` says whether the model used match i (e.g. the
/// model's `used` mapped back to all matches); `None` leaves it 0.
pub fn format_matches_csv(
    matches: &[Match],
    model: Option<&PixelModel>,
    used: Option<&[bool]>,
) -> String {
    let mut s = String::with_capacity(80 * (matches.len() + 1));
    s.push_str(HEADER);
    s.push('\n');
    for (i, m) in matches.iter().enumerate() {
        let _ = write!(
            s,
            "{:.3},{:.3},{:.3},{:.3},{:.5},{}",
            m.photo_xy.0,
            m.photo_xy.1,
            m.render_xy.0,
            m.render_xy.1,
            m.score,
            u8::from(m.inlier)
        );
        match model {
            Some(md) => {
                let (x, y) = md.eval(m.photo_xy.0, m.photo_xy.1);
                let r = (x - m.render_xy.0).hypot(y - m.render_xy.1);
                let u = used.and_then(|u| u.get(i).copied()).unwrap_or(false);
                let _ = writeln!(s, ",{x:.3},{y:.3},{r:.3},{}", u8::from(u));
            }
            None => s.push_str(",,,,0\n"),
        }
    }
    s
}

/// Writes [`format_matches_csv`] to `path` atomically.
pub fn write_matches_csv(
    path: &Path,
    matches: &[Match],
    model: Option<&PixelModel>,
    used: Option<&[bool]>,
) -> Result<()> {
    crate::io::write_bytes_atomic(path, format_matches_csv(matches, model, used).as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gcp::model::{ModelConfig, fit_pixel_model};

    #[test]
    fn columns_and_values() {
        let matches: Vec<Match> = (0..30)
            .map(|i| {
                let (x, y) = ((i * 37 % 101) as f64 + 0.5, (i * 53 % 89) as f64 + 0.5);
                Match {
                    photo_xy: (x, y),
                    render_xy: (x + 3.0 + if i == 4 { 10.0 } else { 0.0 }, y - 2.0),
                    score: 0.9,
                    inlier: i != 4,
                }
            })
            .collect();
        let p: Vec<_> = matches.iter().map(|m| m.photo_xy).collect();
        let r: Vec<_> = matches.iter().map(|m| m.render_xy).collect();
        let model = fit_pixel_model(&p, &r, &ModelConfig::default()).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("f_matches.csv");
        write_matches_csv(&path, &matches, Some(&model), Some(&model.used)).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[0], HEADER);
        assert_eq!(lines.len(), 31);
        let f: Vec<&str> = lines[5].split(',').collect(); // match 4
        assert_eq!(f.len(), 10);
        assert_eq!(f[5], "0");
        assert_eq!(f[9], "0", "clipped by the model");
        let res: f64 = f[8].parse().unwrap();
        assert!((res - 10.0).abs() < 0.01, "{res}");
        let g: Vec<&str> = lines[1].split(',').collect();
        assert_eq!((g[5], g[9]), ("1", "1"));
        assert!(g[8].parse::<f64>().unwrap() < 0.01);
        let none = format_matches_csv(&matches, None, None);
        assert!(none.lines().nth(1).unwrap().ends_with(",1,,,,0"));
    }
}
