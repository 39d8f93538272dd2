//! Physical camera fit: pointing, focal-length scale, radial distortion and
//! one camera-clock offset by robust Levenberg–Marquardt on the photo-pixel
//! reprojection error of ground points (issue 4, item 2 "beyond the paper").
//!
//! The model is the crate's camera ([`Camera::place`] + [`Intrinsics`]): an
//! observation is a photo pixel (+0.5 centre convention) and the ECEF ground
//! point seen there; its residual is `project_ecef(ground) − photo_px`, in
//! full-size photo pixels. One [`CameraModel`] is shared by all frames (a
//! timelapse taken with the camera fixed to the station keeps its pointing in
//! the N–E–U or forward frame); with [`FitOptions::fit_clock`] one clock
//! offset `dt` is shared too, and the station state of frame `f` is asked
//! from the caller's `state(f, dt)` (normally SGP4 at the frame's EXIF time
//! plus `dt`). The offset is observable because a translation of the camera
//! shifts near ground points more than far ones, which no rotation mimics.
//!
//! Robustness: iteratively reweighted least squares with a Huber (default) or
//! Cauchy kernel on the 2-D residual length, then observations whose residual
//! exceeds [`FitOptions::outlier_px`] are dropped and the fit repeated until
//! the inlier set is stable. Uncertainties are 1σ from the covariance
//! (JᵀJ)⁻¹·σ̂² over the inliers, σ̂² = Σ|r|² / (2n − p).
//!
//! The Jacobian is by central differences: it costs 2p extra projections per
//! observation and iteration (p ≤ 6), far less than finding the observations.

use glam::DVec3;
use nalgebra::{DMatrix, DVector};

use crate::camera::{Camera, Intrinsics, OrientationMode, Pointing};
use crate::earth::EarthModel;
use crate::{Error, Result};

/// One ground control observation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Observation {
    /// Full-size photo pixel (pixel centres at +0.5).
    pub photo_px: (f64, f64),
    /// The ground point seen there, ECEF metres.
    pub ground_ecef_m: DVec3,
}

/// The fitted camera: pointing plus the lens terms that differ from the
/// nominal (EXIF) intrinsics.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CameraModel {
    pub pointing: Pointing,
    /// Multiplies the nominal focal length (1 = EXIF value).
    pub focal_scale: f64,
    /// Radial distortion on normalised coordinates (replaces the nominal k1,
    /// see [`Intrinsics::k1`]).
    pub k1: f64,
}

impl CameraModel {
    /// The nominal lens (focal scale 1, the nominal k1) at `pointing`.
    pub fn nominal(pointing: Pointing, nominal: &Intrinsics) -> CameraModel {
        CameraModel {
            pointing,
            focal_scale: 1.0,
            k1: nominal.k1,
        }
    }

    /// The intrinsics of this model for an image described by `nominal`
    /// (any size: the focal scale and k1 do not depend on it).
    pub fn intrinsics(&self, nominal: &Intrinsics) -> Intrinsics {
        Intrinsics {
            focal_m: nominal.focal_m * self.focal_scale,
            k1: self.k1,
            ..*nominal
        }
    }

    /// The placed camera at one station state.
    pub fn camera(
        &self,
        nominal: &Intrinsics,
        earth: &EarthModel,
        position_ecef_m: DVec3,
        velocity_ecef_m_s: DVec3,
    ) -> Camera {
        Camera::place(
            self.intrinsics(nominal),
            earth,
            position_ecef_m,
            velocity_ecef_m_s,
            &self.pointing,
        )
    }

    /// Largest change of yaw, pitch or roll between two models, degrees.
    pub fn max_angle_change_deg(&self, other: &CameraModel) -> f64 {
        let a = &self.pointing;
        let b = &other.pointing;
        [
            a.yaw_rad - b.yaw_rad,
            a.pitch_rad - b.pitch_rad,
            a.roll_rad - b.roll_rad,
        ]
        .iter()
        .map(|d| crate::earth::wrap_pi(*d).abs().to_degrees())
        .fold(0.0, f64::max)
    }
}

/// The robust kernel on the 2-D residual length `s` with scale `c`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RobustLoss {
    /// Plain least squares.
    None,
    /// ρ = s²/2 for s ≤ c, c·(s − c/2) beyond: convex, converges from far.
    Huber,
    /// ρ = c²/2 · ln(1 + s²/c²): redescending, stronger against outliers but
    /// needs a start within a few `c`.
    Cauchy,
}

impl RobustLoss {
    fn rho(self, s: f64, c: f64) -> f64 {
        match self {
            RobustLoss::None => 0.5 * s * s,
            RobustLoss::Huber => {
                if s <= c {
                    0.5 * s * s
                } else {
                    c * (s - 0.5 * c)
                }
            }
            RobustLoss::Cauchy => 0.5 * c * c * (s * s / (c * c)).ln_1p(),
        }
    }
    /// IRLS weight ρ'(s)/s.
    fn weight(self, s: f64, c: f64) -> f64 {
        match self {
            RobustLoss::None => 1.0,
            RobustLoss::Huber => {
                if s <= c {
                    1.0
                } else {
                    c / s
                }
            }
            RobustLoss::Cauchy => 1.0 / (1.0 + s * s / (c * c)),
        }
    }
}

/// What to fit and how.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FitOptions {
    /// Yaw and pitch are always fitted; roll when this is set.
    pub fit_roll: bool,
    pub fit_focal: bool,
    pub fit_k1: bool,
    /// One camera-clock offset shared by all frames.
    pub fit_clock: bool,
    pub loss: RobustLoss,
    /// Scale of the robust kernel, photo px.
    pub robust_scale_px: f64,
    /// Final inlier threshold on the residual length, photo px.
    pub outlier_px: f64,
    /// Levenberg–Marquardt iterations per pass (there is one pass with all
    /// observations and up to [`MAX_INLIER_PASSES`] on the inliers).
    pub max_iterations: usize,
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions {
            fit_roll: true,
            fit_focal: true,
            fit_k1: false,
            fit_clock: false,
            loss: RobustLoss::Huber,
            robust_scale_px: 1.5,
            outlier_px: 3.0,
            max_iterations: 100,
        }
    }
}

/// Passes on the inlier set after the first, robust pass over everything.
pub const MAX_INLIER_PASSES: usize = 4;

/// A fitted parameter (the order of [`FitReport::parameters`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FitParameter {
    /// Radians.
    Yaw,
    /// Radians.
    Pitch,
    /// Radians.
    Roll,
    /// Dimensionless.
    FocalScale,
    /// Dimensionless.
    K1,
    /// Seconds.
    ClockOffset,
}

impl FitParameter {
    const ALL: [FitParameter; 6] = [
        FitParameter::Yaw,
        FitParameter::Pitch,
        FitParameter::Roll,
        FitParameter::FocalScale,
        FitParameter::K1,
        FitParameter::ClockOffset,
    ];

    pub fn name(self) -> &'static str {
        match self {
            FitParameter::Yaw => "yaw",
            FitParameter::Pitch => "pitch",
            FitParameter::Roll => "roll",
            FitParameter::FocalScale => "focal_scale",
            FitParameter::K1 => "k1",
            FitParameter::ClockOffset => "clock_offset",
        }
    }
    fn index(self) -> usize {
        self as usize
    }
    /// Central-difference step: small against the parameter's precision
    /// (1e-6 rad moves a 3000 px focal by 3e-3 px; 1 ms moves the station
    /// 7.7 m), large against f64 rounding of the projection.
    fn diff_step(self) -> f64 {
        match self {
            FitParameter::ClockOffset => 1e-3,
            _ => 1e-6,
        }
    }
    /// A step below this is converged (≪ any useful precision).
    fn converged_step(self) -> f64 {
        match self {
            FitParameter::ClockOffset => 1e-6,
            _ => 1e-10,
        }
    }
}

/// 1σ uncertainties of the fitted parameters (`None`: not fitted).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FitSigmas {
    pub yaw_deg: f64,
    pub pitch_deg: f64,
    pub roll_deg: Option<f64>,
    pub focal_scale: Option<f64>,
    pub k1: Option<f64>,
    pub clock_offset_s: Option<f64>,
}

/// The outcome of [`fit_camera`].
#[derive(Clone, Debug, PartialEq)]
pub struct FitReport {
    pub model: CameraModel,
    /// Camera clock offset, seconds (0 when not fitted): frame `f` was taken
    /// where `state(f, clock_offset_s)` puts the station.
    pub clock_offset_s: f64,
    pub sigmas: FitSigmas,
    /// The fitted parameters, in the order of `covariance`'s rows.
    pub parameters: Vec<FitParameter>,
    /// Covariance of the fitted parameters (rad, dimensionless, s), row-major p×p.
    pub covariance: Vec<f64>,
    /// A-posteriori standard deviation of one pixel coordinate, px.
    pub sigma0_px: f64,
    /// Residual length statistics over the inliers, photo px.
    pub rms_px: f64,
    pub median_px: f64,
    pub p95_px: f64,
    /// Per frame, per observation: residual length within `outlier_px`.
    pub inliers: Vec<Vec<bool>>,
    /// Per frame, per observation: residual length, px (NaN when the point is
    /// behind the fitted camera).
    pub residuals_px: Vec<Vec<f64>>,
    pub inlier_count: usize,
    pub observation_count: usize,
    /// Levenberg–Marquardt iterations over all passes.
    pub iterations: usize,
    /// The last pass reached a stationary point before `max_iterations`.
    pub converged: bool,
    /// The fitted camera of every frame (at `clock_offset_s`).
    pub cameras: Vec<Camera>,
}

/// Caller's station state: frame index, clock offset (s) → (position ECEF m,
/// velocity ECEF m/s).
pub type StateFn<'a> = dyn Fn(usize, f64) -> Result<(DVec3, DVec3)> + 'a;

/// Residual length counted for a point behind the camera: larger than any
/// reprojection error of a sane model, so a trial step that turns a point
/// around is rejected.
const BEHIND_PENALTY_PX: f64 = 1.0e5;

/// All six parameters in [`FitParameter::ALL`] order.
type Full = [f64; 6];

struct Problem<'a> {
    nominal: &'a Intrinsics,
    earth: &'a EarthModel,
    state: &'a StateFn<'a>,
    /// (frame, observation) in frame order.
    obs: Vec<(usize, Observation)>,
    frames: usize,
    mode: OrientationMode,
    active: Vec<FitParameter>,
    opts: FitOptions,
}

/// Residuals of every observation (None: behind the camera or the model is invalid).
type Residuals = Vec<Option<[f64; 2]>>;

impl Problem<'_> {
    fn model(&self, x: &Full) -> CameraModel {
        CameraModel {
            pointing: Pointing {
                yaw_rad: x[0],
                pitch_rad: x[1],
                roll_rad: x[2],
                mode: self.mode,
            },
            focal_scale: x[3],
            k1: x[4],
        }
    }

    fn states(&self, dt: f64) -> Result<Vec<(DVec3, DVec3)>> {
        (0..self.frames)
            .map(|f| {
                let (p, v) = (self.state)(f, dt)?;
                if !(p.is_finite() && v.is_finite()) || p.length() < 1.0 {
                    return Err(Error::param(
                        "station state",
                        format!(
                            "frame {f} at clock offset {dt} s: position {p} m, velocity {v} m/s"
                        ),
                    ));
                }
                Ok((p, v))
            })
            .collect()
    }

    fn cameras(&self, x: &Full, states: &[(DVec3, DVec3)]) -> Vec<Camera> {
        let m = self.model(x);
        states
            .iter()
            .map(|(p, v)| m.camera(self.nominal, self.earth, *p, *v))
            .collect()
    }

    /// A model the camera can represent (a trial step may leave it).
    fn valid(&self, x: &Full) -> bool {
        x.iter().all(|v| v.is_finite())
            && x[3] > 0.01
            && x[3] < 100.0
            && x[4].abs() <= 1.0
            && x[5].abs() <= 3600.0
    }

    fn residuals(&self, x: &Full, states: &[(DVec3, DVec3)]) -> Residuals {
        if !self.valid(x) {
            return vec![None; self.obs.len()];
        }
        let cams = self.cameras(x, states);
        self.obs
            .iter()
            .map(|(f, o)| {
                let (u, v) = cams[*f].project_ecef(o.ground_ecef_m)?;
                let r = [u - o.photo_px.0, v - o.photo_px.1];
                (r[0].is_finite() && r[1].is_finite()).then_some(r)
            })
            .collect()
    }

    fn eval(&self, x: &Full) -> Result<Residuals> {
        if !self.valid(x) {
            return Ok(vec![None; self.obs.len()]);
        }
        let st = self.states(x[5])?;
        Ok(self.residuals(x, &st))
    }

    /// Robust cost over the `used` observations.
    fn cost(&self, r: &Residuals, used: &[bool]) -> f64 {
        let c = self.opts.robust_scale_px;
        r.iter()
            .zip(used)
            .filter(|(_, u)| **u)
            .map(|(r, _)| match r {
                Some(r) => self.opts.loss.rho(r[0].hypot(r[1]), c),
                None => self.opts.loss.rho(BEHIND_PENALTY_PX, c),
            })
            .sum()
    }

    /// Jacobian of every observation's residual with respect to the active
    /// parameters (2 rows each, None when a difference point is invalid).
    fn jacobian(&self, x: &Full, states: &[(DVec3, DVec3)]) -> Result<Vec<Option<Vec<[f64; 2]>>>> {
        let p = self.active.len();
        let mut jac: Vec<Option<Vec<[f64; 2]>>> = vec![Some(vec![[0.0; 2]; p]); self.obs.len()];
        for (j, par) in self.active.iter().enumerate() {
            let h = par.diff_step();
            let mut xp = *x;
            let mut xm = *x;
            xp[par.index()] += h;
            xm[par.index()] -= h;
            let (rp, rm) = if *par == FitParameter::ClockOffset {
                (self.eval(&xp)?, self.eval(&xm)?)
            } else {
                (self.residuals(&xp, states), self.residuals(&xm, states))
            };
            for (i, row) in jac.iter_mut().enumerate() {
                match (row.as_mut(), rp[i], rm[i]) {
                    (Some(row), Some(a), Some(b)) => {
                        row[j] = [(a[0] - b[0]) / (2.0 * h), (a[1] - b[1]) / (2.0 * h)];
                    }
                    _ => *row = None,
                }
            }
        }
        Ok(jac)
    }

    /// Weighted normal equations A = Σ w JᵢᵀJᵢ, g = Σ w Jᵢᵀrᵢ over `used`.
    fn normal(
        &self,
        r: &Residuals,
        jac: &[Option<Vec<[f64; 2]>>],
        used: &[bool],
        robust: bool,
    ) -> (DMatrix<f64>, DVector<f64>) {
        let p = self.active.len();
        let mut a = DMatrix::<f64>::zeros(p, p);
        let mut g = DVector::<f64>::zeros(p);
        let c = self.opts.robust_scale_px;
        for i in 0..self.obs.len() {
            let (Some(ri), Some(ji), true) = (r[i], &jac[i], used[i]) else {
                continue;
            };
            let w = if robust {
                self.opts.loss.weight(ri[0].hypot(ri[1]), c)
            } else {
                1.0
            };
            for k in 0..2 {
                for a_row in 0..p {
                    g[a_row] += w * ji[a_row][k] * ri[k];
                    for a_col in a_row..p {
                        a[(a_row, a_col)] += w * ji[a_row][k] * ji[a_col][k];
                    }
                }
            }
        }
        for row in 0..p {
            for col in 0..row {
                a[(row, col)] = a[(col, row)];
            }
        }
        (a, g)
    }

    /// Names the parameters the normal matrix does not determine.
    fn check_determined(&self, a: &DMatrix<f64>, n_used: usize) -> Result<()> {
        let p = self.active.len();
        let d: Vec<f64> = (0..p).map(|j| a[(j, j)]).collect();
        let mut undetermined: Vec<&str> = Vec::new();
        for (j, dj) in d.iter().enumerate() {
            if !(dj.is_finite() && *dj > 1e-20) {
                undetermined.push(self.active[j].name());
            }
        }
        if undetermined.is_empty() {
            // Scaled to unit diagonal, the matrix is unit-free; a (near) zero
            // eigenvalue is a combination of parameters that no observation moves.
            let n = DMatrix::from_fn(p, p, |r, c| a[(r, c)] / (d[r] * d[c]).sqrt());
            let eig = nalgebra::SymmetricEigen::new(n);
            for (k, ev) in eig.eigenvalues.iter().enumerate() {
                if !(ev.is_finite() && *ev > 1e-10) {
                    for j in 0..p {
                        let name = self.active[j].name();
                        if eig.eigenvectors[(j, k)].abs() > 0.2 && !undetermined.contains(&name) {
                            undetermined.push(name);
                        }
                    }
                }
            }
        }
        if undetermined.is_empty() {
            return Ok(());
        }
        Err(Error::no_data(format!(
            "degenerate geometry: the {n_used} observations do not determine {} \
             (the normal matrix is singular; spread the points over the frame, or fix those parameters)",
            undetermined.join(", ")
        )))
    }

    /// One Levenberg–Marquardt pass over the `used` observations.
    /// Returns (x, iterations, converged).
    fn lm(&self, mut x: Full, used: &[bool]) -> Result<(Full, usize, bool)> {
        let p = self.active.len();
        let mut lambda = 1e-3;
        let mut r = self.eval(&x)?;
        let mut cost = self.cost(&r, used);
        for it in 0..self.opts.max_iterations {
            let st = self.states(x[5])?;
            let jac = self.jacobian(&x, &st)?;
            let (a, g) = self.normal(&r, &jac, used, true);
            let mut accepted = false;
            let mut small_step = false;
            while lambda <= 1e12 {
                let mut m = a.clone();
                for j in 0..p {
                    m[(j, j)] += lambda * a[(j, j)].max(1e-12);
                }
                let Some(ch) = m.cholesky() else {
                    lambda *= 10.0;
                    continue;
                };
                let delta = ch.solve(&(-&g));
                let mut xt = x;
                for (j, par) in self.active.iter().enumerate() {
                    xt[par.index()] += delta[j];
                }
                small_step = self
                    .active
                    .iter()
                    .enumerate()
                    .all(|(j, par)| delta[j].abs() < par.converged_step());
                let rt = self.eval(&xt)?;
                let ct = self.cost(&rt, used);
                if ct.is_finite() && ct <= cost {
                    let rel = (cost - ct) / cost.max(1e-300);
                    x = xt;
                    r = rt;
                    cost = ct;
                    lambda = (lambda / 3.0).max(1e-9);
                    accepted = true;
                    small_step |= rel < 1e-13;
                    break;
                }
                if small_step {
                    break;
                }
                lambda *= 4.0;
            }
            if small_step || !accepted {
                // No step lowers the cost: a (numerical) minimum.
                return Ok((x, it + 1, true));
            }
        }
        Ok((x, self.opts.max_iterations, false))
    }
}

fn check_options(opts: &FitOptions) -> Result<()> {
    if !(opts.robust_scale_px.is_finite() && opts.robust_scale_px > 0.0) {
        return Err(Error::param(
            "robust_scale_px",
            format!("{} is not > 0", opts.robust_scale_px),
        ));
    }
    if !(opts.outlier_px.is_finite() && opts.outlier_px > 0.0) {
        return Err(Error::param(
            "outlier_px",
            format!("{} is not > 0", opts.outlier_px),
        ));
    }
    if opts.max_iterations == 0 {
        return Err(Error::param("max_iterations", "must be ≥ 1"));
    }
    Ok(())
}

fn check_start(start: &CameraModel) -> Result<()> {
    let p = &start.pointing;
    if ![p.yaw_rad, p.pitch_rad, p.roll_rad]
        .iter()
        .all(|v| v.is_finite())
    {
        return Err(Error::param(
            "start pointing",
            format!(
                "yaw {} / pitch {} / roll {} rad are not all finite",
                p.yaw_rad, p.pitch_rad, p.roll_rad
            ),
        ));
    }
    if !(start.focal_scale.is_finite() && start.focal_scale > 0.01 && start.focal_scale < 100.0) {
        return Err(Error::param(
            "start focal_scale",
            format!("{} is outside (0.01, 100)", start.focal_scale),
        ));
    }
    if !(start.k1.is_finite() && start.k1.abs() <= 1.0) {
        return Err(Error::param(
            "start k1",
            format!("{} is outside [−1, 1]", start.k1),
        ));
    }
    Ok(())
}

/// Value at quantile `q` ∈ [0, 1] of sorted values (nearest rank).
fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let k = ((sorted.len() as f64 * q).ceil() as usize).clamp(1, sorted.len());
    sorted[k - 1]
}

/// Fit one camera model (and optionally one clock offset) to the
/// observations of all `frames`; see the module documentation.
///
/// Per-frame use: one frame and `fit_clock = false`, seeded with the
/// previous frame's model.
///
/// # Errors
/// - [`Error::Parameter`]: non-finite observations, start or options,
///   invalid nominal intrinsics, or a station state that is not finite.
/// - [`Error::NoData`]: no observations, fewer observations than fitted
///   parameters (before or after the outlier rejection), most points behind
///   the start camera, or a geometry that does not determine some parameter
///   (named in the message).
/// - Whatever `state` returns.
pub fn fit_camera(
    nominal: &Intrinsics,
    earth: &EarthModel,
    state: &StateFn<'_>,
    frames: &[Vec<Observation>],
    start: &CameraModel,
    opts: &FitOptions,
) -> Result<FitReport> {
    nominal.validate()?;
    check_options(opts)?;
    check_start(start)?;
    let mut obs = Vec::new();
    for (f, frame) in frames.iter().enumerate() {
        for (i, o) in frame.iter().enumerate() {
            if !(o.photo_px.0.is_finite()
                && o.photo_px.1.is_finite()
                && o.ground_ecef_m.is_finite())
            {
                return Err(Error::param(
                    "observation",
                    format!(
                        "frame {f}, observation {i}: photo px ({}, {}), ground {} m is not finite",
                        o.photo_px.0, o.photo_px.1, o.ground_ecef_m
                    ),
                ));
            }
            obs.push((f, *o));
        }
    }
    let active: Vec<FitParameter> = FitParameter::ALL
        .into_iter()
        .filter(|p| match p {
            FitParameter::Yaw | FitParameter::Pitch => true,
            FitParameter::Roll => opts.fit_roll,
            FitParameter::FocalScale => opts.fit_focal,
            FitParameter::K1 => opts.fit_k1,
            FitParameter::ClockOffset => opts.fit_clock,
        })
        .collect();
    if obs.is_empty() {
        return Err(Error::no_data(format!(
            "no observations in the {} frame(s) to fit the camera to",
            frames.len()
        )));
    }
    if obs.len() < active.len() {
        return Err(Error::no_data(format!(
            "{} observations cannot determine {} parameters ({})",
            obs.len(),
            active.len(),
            active
                .iter()
                .map(|p| p.name())
                .collect::<Vec<_>>()
                .join(", ")
        )));
    }
    let prob = Problem {
        nominal,
        earth,
        state,
        obs,
        frames: frames.len(),
        mode: start.pointing.mode,
        active,
        opts: *opts,
    };
    let n = prob.obs.len();
    let p = prob.active.len();
    let mut x: Full = [
        start.pointing.yaw_rad,
        start.pointing.pitch_rad,
        start.pointing.roll_rad,
        start.focal_scale,
        start.k1,
        0.0,
    ];

    // The start must see the points, and the points must determine the parameters.
    let r0 = prob.eval(&x)?;
    let in_front = r0.iter().filter(|r| r.is_some()).count();
    if in_front < p {
        return Err(Error::no_data(format!(
            "only {in_front} of {n} ground points are in front of the start camera; \
             {p} are needed (is the start pointing right?)"
        )));
    }
    let all = vec![true; n];
    {
        let st = prob.states(x[5])?;
        let jac = prob.jacobian(&x, &st)?;
        let (a, _) = prob.normal(&r0, &jac, &all, false);
        prob.check_determined(&a, n)?;
    }

    // Robust pass over everything, then passes on the inliers until stable.
    let (x1, mut iterations, mut converged) = prob.lm(x, &all)?;
    x = x1;
    let inliers_of = |r: &Residuals| -> Vec<bool> {
        r.iter()
            .map(|r| r.is_some_and(|r| r[0].hypot(r[1]) <= opts.outlier_px))
            .collect()
    };
    let mut r = prob.eval(&x)?;
    let mut used = inliers_of(&r);
    for _ in 0..MAX_INLIER_PASSES {
        let k = used.iter().filter(|u| **u).count();
        if k < p {
            return Err(Error::no_data(format!(
                "only {k} of {n} observations are within {} px of the fitted camera; \
                 {p} are needed",
                opts.outlier_px
            )));
        }
        let (x2, it, conv) = prob.lm(x, &used)?;
        x = x2;
        iterations += it;
        converged = conv;
        r = prob.eval(&x)?;
        let next = inliers_of(&r);
        if next == used {
            break;
        }
        used = next;
    }
    let k = used.iter().filter(|u| **u).count();
    if k < p {
        return Err(Error::no_data(format!(
            "only {k} of {n} observations are within {} px of the fitted camera; {p} are needed",
            opts.outlier_px
        )));
    }

    // Covariance over the inliers.
    let st = prob.states(x[5])?;
    let jac = prob.jacobian(&x, &st)?;
    let (a, _) = prob.normal(&r, &jac, &used, false);
    prob.check_determined(&a, k)?;
    let lengths: Vec<f64> = r
        .iter()
        .map(|r| r.map_or(f64::NAN, |r| r[0].hypot(r[1])))
        .collect();
    let mut inlier_lengths: Vec<f64> = lengths
        .iter()
        .zip(&used)
        .filter(|(_, u)| **u)
        .map(|(s, _)| *s)
        .collect();
    inlier_lengths.sort_by(f64::total_cmp);
    let sum2: f64 = inlier_lengths.iter().map(|s| s * s).sum();
    let dof = (2 * k).saturating_sub(p).max(1);
    let sigma0_2 = sum2 / dof as f64;
    let cov = a.clone().try_inverse().ok_or_else(|| {
        Error::no_data(format!(
            "degenerate geometry: the normal matrix of the {k} inliers cannot be inverted"
        ))
    })? * sigma0_2;
    let sigma_of = |par: FitParameter| -> Option<f64> {
        prob.active
            .iter()
            .position(|q| *q == par)
            .map(|j| cov[(j, j)].max(0.0).sqrt())
    };
    let sigmas = FitSigmas {
        yaw_deg: sigma_of(FitParameter::Yaw).unwrap_or(0.0).to_degrees(),
        pitch_deg: sigma_of(FitParameter::Pitch).unwrap_or(0.0).to_degrees(),
        roll_deg: sigma_of(FitParameter::Roll).map(f64::to_degrees),
        focal_scale: sigma_of(FitParameter::FocalScale),
        k1: sigma_of(FitParameter::K1),
        clock_offset_s: sigma_of(FitParameter::ClockOffset),
    };

    let mut inliers = Vec::with_capacity(frames.len());
    let mut residuals_px = Vec::with_capacity(frames.len());
    let mut at = 0;
    for frame in frames {
        inliers.push(used[at..at + frame.len()].to_vec());
        residuals_px.push(lengths[at..at + frame.len()].to_vec());
        at += frame.len();
    }
    Ok(FitReport {
        model: prob.model(&x),
        clock_offset_s: x[5],
        sigmas,
        parameters: prob.active.clone(),
        covariance: cov.transpose().iter().copied().collect(),
        sigma0_px: sigma0_2.sqrt(),
        rms_px: (sum2 / k as f64).sqrt(),
        median_px: quantile(&inlier_lengths, 0.5),
        p95_px: quantile(&inlier_lengths, 0.95),
        inliers,
        residuals_px,
        inlier_count: k,
        observation_count: n,
        iterations,
        converged,
        cameras: prob.cameras(&x, &st),
    })
}

#[cfg(test)]
mod tests;
