//! Match outputs: CSV, a side-by-side PNG, and the `issgeo match` command.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use image::{Rgb, RgbImage};

use super::{Match, MatchSet, Matcher, MatcherConfig};
use crate::error::{Error, Result};

/// `<path>.tmp` beside `path`.
fn tmp_path(path: &Path) -> PathBuf {
    let mut name = path
        .file_name()
        .map(|n| n.to_os_string())
        .unwrap_or_default();
    name.push(".tmp");
    path.with_file_name(name)
}

/// Writes `<path>.tmp` with `write`, then renames it onto `path`, so a
/// reader never sees a half-written file.
fn write_atomically(path: &Path, write: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    let tmp = tmp_path(path);
    if let Err(e) = write(&tmp) {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}

/// Writes matches as CSV with header `photo_x,photo_y,render_x,render_y,score,inlier`
/// (full-size pixels, +0.5 centre convention; inlier 1/0).
pub fn write_matches_csv(path: &Path, matches: &[Match]) -> Result<()> {
    write_atomically(path, |tmp| {
        let f = std::fs::File::create(tmp).map_err(|e| Error::io(tmp, e))?;
        let mut w = std::io::BufWriter::new(f);
        let io = |e| Error::io(tmp, e);
        writeln!(w, "photo_x,photo_y,render_x,render_y,score,inlier").map_err(io)?;
        for m in matches {
            writeln!(
                w,
                "{:.3},{:.3},{:.3},{:.3},{:.5},{}",
                m.photo_xy.0,
                m.photo_xy.1,
                m.render_xy.0,
                m.render_xy.1,
                m.score,
                u8::from(m.inlier)
            )
            .map_err(io)?;
        }
        w.into_inner()
            .map_err(|e| Error::io(tmp, e.into_error()))?
            .sync_all()
            .map_err(io)
    })
}

const INLIER: Rgb<u8> = Rgb([40, 255, 40]);
const OUTLIER: Rgb<u8> = Rgb([255, 40, 40]);

fn put(img: &mut RgbImage, x: i64, y: i64, c: Rgb<u8>) {
    if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
        img.put_pixel(x as u32, y as u32, c);
    }
}

/// A 1-px line (Bresenham) between pixel centres `a` and `b`.
fn line(img: &mut RgbImage, a: (f64, f64), b: (f64, f64), c: Rgb<u8>) {
    let (mut x0, mut y0) = (a.0.floor() as i64, a.1.floor() as i64);
    let (x1, y1) = (b.0.floor() as i64, b.1.floor() as i64);
    let (dx, dy) = ((x1 - x0).abs(), -(y1 - y0).abs());
    let (sx, sy) = (if x0 < x1 { 1 } else { -1 }, if y0 < y1 { 1 } else { -1 });
    let mut err = dx + dy;
    loop {
        put(img, x0, y0, c);
        if x0 == x1 && y0 == y1 {
            break;
        }
        let e2 = 2 * err;
        if e2 >= dy {
            err += dy;
            x0 += sx;
        }
        if e2 <= dx {
            err += dx;
            y0 += sy;
        }
    }
}

/// A small circle (radius 3 px) around a point.
fn ring(img: &mut RgbImage, p: (f64, f64), c: Rgb<u8>) {
    let (cx, cy) = (p.0.floor() as i64, p.1.floor() as i64);
    for dy in -3i64..=3 {
        for dx in -3i64..=3 {
            let d2 = dx * dx + dy * dy;
            if (5..=10).contains(&d2) {
                put(img, cx + dx, cy + dy, c);
            }
        }
    }
}

/// The side-by-side picture: photo left, render right, both scaled to the
/// same height (at most 1200 px); outliers red, inliers green on top.
pub fn render_matches_image(photo: &RgbImage, render: &RgbImage, matches: &[Match]) -> RgbImage {
    let height = photo.height().max(render.height()).min(1200).max(1);
    let scaled = |img: &RgbImage| {
        let s = f64::from(height) / f64::from(img.height().max(1));
        let w = ((f64::from(img.width()) * s).round() as u32).max(1);
        (
            image::imageops::resize(img, w, height, image::imageops::FilterType::Triangle),
            s,
        )
    };
    let (p, sp) = scaled(photo);
    let (r, sr) = scaled(render);
    let mut canvas = RgbImage::new(p.width() + r.width(), height);
    image::imageops::replace(&mut canvas, &p, 0, 0);
    image::imageops::replace(&mut canvas, &r, i64::from(p.width()), 0);
    let off = f64::from(p.width());
    for pass_inliers in [false, true] {
        for m in matches.iter().filter(|m| m.inlier == pass_inliers) {
            let a = (m.photo_xy.0 * sp, m.photo_xy.1 * sp);
            let b = (off + m.render_xy.0 * sr, m.render_xy.1 * sr);
            let c = if m.inlier { INLIER } else { OUTLIER };
            line(&mut canvas, a, b, c);
            ring(&mut canvas, a, c);
            ring(&mut canvas, b, c);
        }
    }
    canvas
}

/// Writes [`render_matches_image`] as a PNG (atomically).
pub fn draw_matches_png(
    path: &Path,
    photo: &RgbImage,
    render: &RgbImage,
    matches: &[Match],
) -> Result<()> {
    let canvas = render_matches_image(photo, render, matches);
    write_atomically(path, |tmp| {
        canvas
            .save_with_format(tmp, image::ImageFormat::Png)
            .map_err(|e| Error::decode(tmp, format!("cannot write PNG: {e}")))
    })
}

/// What `issgeo match` reports.
#[derive(Debug, Clone)]
pub struct MatchSummary {
    pub photo_keypoints: usize,
    pub render_keypoints: usize,
    pub matches: usize,
    pub inliers: usize,
    /// Photo px → render px.
    pub homography: Option<[[f64; 3]; 3]>,
    pub homography_rms_px: f64,
    /// Why there are no matches or no model, when so.
    pub note: Option<String>,
    /// Model loading, matching (see `timings`) and total wall time, s.
    pub load_s: f64,
    pub timings: super::MatchTimings,
    pub total_s: f64,
}

impl std::fmt::Display for MatchSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} photo / {} render keypoints, {} matches, {} inliers",
            self.photo_keypoints, self.render_keypoints, self.matches, self.inliers
        )?;
        if self.homography.is_some() {
            write!(f, " (homography rms {:.2} px)", self.homography_rms_px)?;
        }
        write!(
            f,
            "; load {:.2} s, detect {:.2} s, LightGlue {:.2} s, total {:.2} s",
            self.load_s, self.timings.detect_s, self.timings.lightglue_s, self.total_s
        )?;
        if let Some(n) = &self.note {
            write!(f, "; note: {n}")?;
        }
        Ok(())
    }
}

fn load_rgb(path: &Path) -> Result<RgbImage> {
    let img = image::ImageReader::open(path)
        .map_err(|e| Error::io(path, e))?
        .with_guessed_format()
        .map_err(|e| Error::io(path, e))?
        .decode()
        .map_err(|e| Error::decode(path, format!("cannot decode image: {e}")))?;
    Ok(img.to_rgb8())
}

/// `issgeo match --photo P --render R --out matches.csv [--png out.png]`:
/// matches the photo against the render, writes the CSV (always, possibly
/// with no rows) and optionally the PNG.
pub fn run_match_cli(
    photo: &Path,
    render: &Path,
    out_csv: &Path,
    png: Option<&Path>,
    cfg: MatcherConfig,
) -> Result<MatchSummary> {
    let t0 = Instant::now();
    let photo_img = load_rgb(photo)?;
    let render_img = load_rgb(render)?;
    let matcher = Matcher::new(cfg)?;
    let load_s = t0.elapsed().as_secs_f64();
    let set: MatchSet = matcher
        .match_images(&render_img, &photo_img)
        .map_err(|e| match e {
            Error::Parameter { name, message } if name == "photo" || name == "render" => {
                Error::Parameter {
                    name: format!(
                        "{name} {}",
                        if name == "photo" {
                            photo.display()
                        } else {
                            render.display()
                        }
                    ),
                    message,
                }
            }
            other => other,
        })?;
    write_matches_csv(out_csv, &set.matches)?;
    if let Some(p) = png {
        draw_matches_png(p, &photo_img, &render_img, &set.matches)?;
    }
    Ok(MatchSummary {
        photo_keypoints: set.photo_keypoints,
        render_keypoints: set.render_keypoints,
        matches: set.matches.len(),
        inliers: set.inlier_count,
        homography: set.homography,
        homography_rms_px: set.homography_rms_px,
        note: set.note,
        load_s,
        timings: set.timings,
        total_s: t0.elapsed().as_secs_f64(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_has_the_header_and_one_row_per_match() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("m.csv");
        let ms = [
            Match {
                photo_xy: (1.5, 2.25),
                render_xy: (3.0, 4.0),
                score: 0.9,
                inlier: true,
            },
            Match {
                photo_xy: (10.0, 20.0),
                render_xy: (30.0, 40.0),
                score: 0.25,
                inlier: false,
            },
        ];
        write_matches_csv(&p, &ms).unwrap();
        let s = std::fs::read_to_string(&p).unwrap();
        assert_eq!(
            s,
            "photo_x,photo_y,render_x,render_y,score,inlier\n1.500,2.250,3.000,4.000,0.90000,1\n\
             10.000,20.000,30.000,40.000,0.25000,0\n"
        );
        assert!(!tmp_path(&p).exists());
    }

    #[test]
    fn csv_into_a_missing_folder_names_the_file() {
        let e = write_matches_csv(Path::new("/nonexistent-dir/m.csv"), &[]).unwrap_err();
        assert!(e.to_string().contains("/nonexistent-dir/m.csv.tmp"), "{e}");
    }

    #[test]
    fn drawing_puts_inlier_lines_across_the_two_halves() {
        let photo = RgbImage::new(40, 30);
        let render = RgbImage::new(60, 30);
        let m = Match {
            photo_xy: (10.5, 15.5),
            render_xy: (30.5, 15.5),
            score: 1.0,
            inlier: true,
        };
        let img = render_matches_image(&photo, &render, &[m]);
        assert_eq!(img.dimensions(), (100, 30));
        // The horizontal line runs from x = 10 to x = 40 + 30 on row 15.
        for x in 10..=70 {
            assert_eq!(*img.get_pixel(x, 15), INLIER, "x = {x}");
        }
        assert_eq!(*img.get_pixel(5, 5), Rgb([0, 0, 0]));
    }
}
