//! The last level of the DISK U-Net, evaluated in Rust (the "fused tail").
//!
//! In the ONNX graph that level is: `X = Concat(Resize×2(U), S)` (bilinear,
//! half-pixel), InstanceNorm of `X` (no affine), PReLU, then a 5×5
//! convolution to 129 channels (1 heatmap + 128 descriptor channels). At
//! 1024² the level is ~85 % of the network's multiply-adds and holds several
//! 80–129-channel full-resolution tensors. Here the heatmap channel is
//! computed in horizontal strips whose normalised features are rebuilt on the
//! fly from `U` (half resolution) and `S` (the skip connection), and the
//! descriptor channels only at the keypoints. Same maths; f32 with f64
//! statistics.

use rayon::prelude::*;

use super::detect::Peak;
use super::models::{DESC_DIM, DescriptorHead};

/// Parameters of the level, read from the graph.
#[derive(Debug, Clone)]
pub(crate) struct FusedTail {
    /// Channels of `U` (upsampled) and of `S` (skip); `U` comes first in
    /// the concatenation when `up_first`.
    pub up_channels: usize,
    pub skip_channels: usize,
    pub up_first: bool,
    /// InstanceNorm epsilon.
    pub eps: f32,
    /// PReLU slope per concatenated channel.
    pub slope: Vec<f32>,
    /// Heatmap channel of the convolution: `[C · k · k]` and its bias.
    pub heat_weights: Vec<f32>,
    pub heat_bias: f32,
    /// Descriptor channels of the convolution (`in_channels = C`).
    pub head: DescriptorHead,
}

/// The two tensors the truncated graph returns for a padded `hp × wp` input.
pub(crate) struct TailInput<'a> {
    /// `[up_channels, hp/2, wp/2]`.
    pub up: &'a [f32],
    /// `[skip_channels, hp, wp]`.
    pub skip: &'a [f32],
    pub hp: usize,
    pub wp: usize,
}

/// Per-channel normalisation: `f = (x − mean) · inv_std`.
pub(crate) struct Stats {
    mean: Vec<f32>,
    inv_std: Vec<f32>,
}

/// Bilinear ×2 half-pixel taps for output index `o` of an axis with `n`
/// input samples: `(i0, w0, i1, w1)`, edges clamped (as ONNX Resize).
fn taps(o: usize, n: usize) -> (usize, f32, usize, f32) {
    let i = o / 2;
    if o % 2 == 0 {
        (i.saturating_sub(1), 0.25, i, 0.75)
    } else {
        (i, 0.75, (i + 1).min(n - 1), 0.25)
    }
}

/// Rows of output strips (plus a 2-row halo each side).
const STRIP_ROWS: usize = 32;

impl FusedTail {
    fn channels(&self) -> usize {
        self.up_channels + self.skip_channels
    }

    /// Which source a concatenated channel comes from: `(is_up, index)`.
    fn source(&self, c: usize) -> (bool, usize) {
        if self.up_first {
            if c < self.up_channels {
                (true, c)
            } else {
                (false, c - self.up_channels)
            }
        } else if c < self.skip_channels {
            (false, c)
        } else {
            (true, c - self.skip_channels)
        }
    }

    /// Row `r` of concatenated channel `c` before normalisation, into `out`
    /// (`wp` values); `vrow` is scratch of `wp/2`.
    fn raw_row(&self, inp: &TailInput, c: usize, r: usize, out: &mut [f32], vrow: &mut [f32]) {
        let (is_up, i) = self.source(c);
        let (hp, wp) = (inp.hp, inp.wp);
        if !is_up {
            out.copy_from_slice(&inp.skip[(i * hp + r) * wp..][..wp]);
            return;
        }
        let (h2, w2) = (hp / 2, wp / 2);
        let plane = &inp.up[i * h2 * w2..][..h2 * w2];
        let (r0, a0, r1, a1) = taps(r, h2);
        let (u0, u1) = (&plane[r0 * w2..][..w2], &plane[r1 * w2..][..w2]);
        for ((v, p), q) in vrow.iter_mut().zip(u0).zip(u1) {
            *v = a0 * p + a1 * q;
        }
        // Horizontal ×2 in pairs: out[2j] = ¼·v[j−1] + ¾·v[j],
        // out[2j+1] = ¾·v[j] + ¼·v[j+1], edges clamped.
        for (j, pair) in out.chunks_exact_mut(2).enumerate() {
            let v = vrow[j];
            let left = vrow[j.saturating_sub(1)];
            let right = vrow[(j + 1).min(w2 - 1)];
            pair[0] = 0.25 * left + 0.75 * v;
            pair[1] = 0.75 * v + 0.25 * right;
        }
    }

    /// InstanceNorm statistics over the whole padded map (as the network).
    pub fn stats(&self, inp: &TailInput, pool: Option<&rayon::ThreadPool>) -> Stats {
        let n = (inp.hp * inp.wp) as f64;
        let one = |c: usize| {
            let mut row = vec![0f32; inp.wp];
            let mut vrow = vec![0f32; inp.wp / 2];
            let (mut s, mut s2) = (0f64, 0f64);
            for r in 0..inp.hp {
                self.raw_row(inp, c, r, &mut row, &mut vrow);
                // Eight independent f32 lanes per row (vectorisable), rows
                // accumulated in f64.
                let (mut a, mut a2) = ([0f32; 8], [0f32; 8]);
                let chunks = row.chunks_exact(8);
                let rest = chunks.remainder();
                for ch in chunks {
                    for l in 0..8 {
                        a[l] += ch[l];
                        a2[l] += ch[l] * ch[l];
                    }
                }
                let (mut rs, mut rs2) = (0f64, 0f64);
                for l in 0..8 {
                    rs += f64::from(a[l]);
                    rs2 += f64::from(a2[l]);
                }
                for &v in rest {
                    rs += f64::from(v);
                    rs2 += f64::from(v) * f64::from(v);
                }
                s += rs;
                s2 += rs2;
            }
            let mean = s / n;
            let var = (s2 / n - mean * mean).max(0.0);
            (
                mean as f32,
                (1.0 / (var + f64::from(self.eps)).sqrt()) as f32,
            )
        };
        let per: Vec<(f32, f32)> = match pool {
            Some(p) => p.install(|| (0..self.channels()).into_par_iter().map(one).collect()),
            None => (0..self.channels()).map(one).collect(),
        };
        Stats {
            mean: per.iter().map(|p| p.0).collect(),
            inv_std: per.iter().map(|p| p.1).collect(),
        }
    }

    fn activate(&self, c: usize, st: &Stats, v: f32) -> f32 {
        let f = (v - st.mean[c]) * st.inv_std[c];
        if f >= 0.0 { f } else { self.slope[c] * f }
    }

    /// The heatmap logits of the `hd × wd` crop, row-major with stride `wd`.
    pub fn heatmap(
        &self,
        inp: &TailInput,
        st: &Stats,
        hd: usize,
        wd: usize,
        pool: Option<&rayon::ThreadPool>,
    ) -> Vec<f32> {
        let mut heat = vec![0f32; hd * wd];
        let strips =
            |(s, out): (usize, &mut [f32])| self.heat_strip(inp, st, s * STRIP_ROWS, wd, out);
        match pool {
            Some(p) => p.install(|| {
                heat.par_chunks_mut(STRIP_ROWS * wd)
                    .enumerate()
                    .for_each(strips)
            }),
            None => heat
                .chunks_mut(STRIP_ROWS * wd)
                .enumerate()
                .for_each(strips),
        }
        heat
    }

    /// One strip of output rows starting at `y0` (`out.len() / wd` rows).
    fn heat_strip(&self, inp: &TailInput, st: &Stats, y0: usize, wd: usize, out: &mut [f32]) {
        let k = self.head.kernel;
        let pad = k / 2;
        let rows = out.len() / wd;
        let c_all = self.channels();
        // Feature buffer: buffer row b is feature row y0 − pad + b, buffer
        // column j is feature column j − pad; zero outside the padded map
        // (the convolution's zero padding).
        let (br, bw) = (rows + 2 * pad, inp.wp + 2 * pad);
        let plane = br * bw;
        let mut buf = vec![0f32; c_all * plane];
        let mut row = vec![0f32; inp.wp];
        let mut vrow = vec![0f32; inp.wp / 2];
        for c in 0..c_all {
            for b in 0..br {
                let Some(r) = (y0 + b).checked_sub(pad).filter(|r| *r < inp.hp) else {
                    continue;
                };
                self.raw_row(inp, c, r, &mut row, &mut vrow);
                let dst = &mut buf[c * plane + b * bw + pad..][..inp.wp];
                for (d, &v) in dst.iter_mut().zip(&row) {
                    *d = self.activate(c, st, v);
                }
            }
        }
        // G[s] = Σ_c w[c, s] · F[c] for each of the k² taps s (one GEMM),
        // then heat(y, x) = bias + Σ_s G[s](y + ky, x + kx).
        let f = nalgebra::DMatrixView::from_slice(&buf, plane, c_all);
        let w = nalgebra::DMatrix::from_fn(c_all, k * k, |c, s| self.heat_weights[c * k * k + s]);
        let g = f * w;
        let g = g.as_slice();
        for (y, orow) in out.chunks_mut(wd).enumerate() {
            orow.fill(self.heat_bias);
            for ky in 0..k {
                for kx in 0..k {
                    let src = &g[(ky * k + kx) * plane + (y + ky) * bw + kx..][..wd];
                    for (o, s) in orow.iter_mut().zip(src) {
                        *o += s;
                    }
                }
            }
        }
    }

    /// Normalised, activated feature of channel `c` at `(r, x)` of the padded
    /// map (zero outside it): the reference the fast paths are tested against.
    #[cfg(test)]
    fn feature_at(&self, inp: &TailInput, st: &Stats, c: usize, r: isize, x: isize) -> f32 {
        let (hp, wp) = (inp.hp as isize, inp.wp as isize);
        if r < 0 || x < 0 || r >= hp || x >= wp {
            return 0.0;
        }
        let (r, x) = (r as usize, x as usize);
        let (is_up, i) = self.source(c);
        let v = if is_up {
            let (h2, w2) = (inp.hp / 2, inp.wp / 2);
            let p = &inp.up[i * h2 * w2..];
            let (r0, a0, r1, a1) = taps(r, h2);
            let (j0, b0, j1, b1) = taps(x, w2);
            let row = |rr: usize| b0 * p[rr * w2 + j0] + b1 * p[rr * w2 + j1];
            a0 * row(r0) + a1 * row(r1)
        } else {
            inp.skip[(i * inp.hp + r) * inp.wp + x]
        };
        self.activate(c, st, v)
    }

    /// Descriptors (`[n · DESC_DIM]`, not normalised) at the peaks.
    pub fn descriptors(&self, inp: &TailInput, st: &Stats, peaks: &[Peak]) -> Vec<f32> {
        let (c_all, k) = (self.channels(), self.head.kernel);
        let pad = k / 2;
        let taps_n = c_all * k * k;
        let (h2, w2) = (inp.hp / 2, inp.wp / 2);
        let mut patches = vec![0f32; peaks.len() * taps_n];
        for (pk, dst) in peaks.iter().zip(patches.chunks_mut(taps_n)) {
            // Rows/columns of the window inside the padded map, with their
            // upsampling taps (computed once for all channels).
            let rows: Vec<Option<(usize, (usize, f32, usize, f32))>> = (0..k)
                .map(|ky| {
                    (pk.y + ky)
                        .checked_sub(pad)
                        .filter(|r| *r < inp.hp)
                        .map(|r| (r, taps(r, h2)))
                })
                .collect();
            let cols: Vec<Option<(usize, (usize, f32, usize, f32))>> = (0..k)
                .map(|kx| {
                    (pk.x + kx)
                        .checked_sub(pad)
                        .filter(|x| *x < inp.wp)
                        .map(|x| (x, taps(x, w2)))
                })
                .collect();
            for c in 0..c_all {
                let (is_up, i) = self.source(c);
                for (ky, row) in rows.iter().enumerate() {
                    let Some((r, (r0, a0, r1, a1))) = *row else {
                        continue;
                    };
                    for (kx, col) in cols.iter().enumerate() {
                        let Some((x, (j0, b0, j1, b1))) = *col else {
                            continue;
                        };
                        let v = if is_up {
                            let p = &inp.up[i * h2 * w2..];
                            let at = |rr: usize| b0 * p[rr * w2 + j0] + b1 * p[rr * w2 + j1];
                            a0 * at(r0) + a1 * at(r1)
                        } else {
                            inp.skip[(i * inp.hp + r) * inp.wp + x]
                        };
                        dst[(c * k + ky) * k + kx] = self.activate(c, st, v);
                    }
                }
            }
        }
        head_product(&patches, &self.head, peaks.len())
    }
}

/// `[n, taps]` patches times the head's weights plus bias: `[n, DESC_DIM]`.
pub(crate) fn head_product(patches: &[f32], head: &DescriptorHead, n: usize) -> Vec<f32> {
    if n == 0 {
        return Vec::new();
    }
    let taps = head.in_channels * head.kernel * head.kernel;
    // nalgebra is column-major: row-major [n, taps] is column-major
    // [taps, n]; the weights [DESC_DIM, taps] are column-major [taps, DESC_DIM].
    let p = nalgebra::DMatrixView::from_slice(patches, taps, n);
    let w = nalgebra::DMatrixView::from_slice(&head.weights, taps, DESC_DIM);
    let mut out = w.transpose() * p;
    for mut col in out.column_iter_mut() {
        for (v, b) in col.iter_mut().zip(&head.bias) {
            *v += b;
        }
    }
    out.as_slice().to_vec()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn upsampling_taps_follow_half_pixel_with_clamped_edges() {
        assert_eq!(taps(0, 4), (0, 0.25, 0, 0.75));
        assert_eq!(taps(1, 4), (0, 0.75, 1, 0.25));
        assert_eq!(taps(2, 4), (0, 0.25, 1, 0.75));
        assert_eq!(taps(7, 4), (3, 0.75, 3, 0.25));
    }

    /// The strip GEMM path and the point path give the same heatmap as a
    /// direct evaluation of the level's maths.
    #[test]
    fn strips_equal_direct_evaluation() {
        let (cu, cs, k, hp, wp) = (3, 2, 5, 16, 16);
        let c = cu + cs;
        let up: Vec<f32> = (0..cu * hp / 2 * wp / 2)
            .map(|i| ((i * 7919 % 23) as f32) * 0.3 - 2.0)
            .collect();
        let skip: Vec<f32> = (0..cs * hp * wp)
            .map(|i| ((i * 104729 % 31) as f32) * 0.1 - 1.0)
            .collect();
        let tail = FusedTail {
            up_channels: cu,
            skip_channels: cs,
            up_first: true,
            eps: 1e-5,
            slope: (0..c).map(|i| 0.1 * i as f32).collect(),
            heat_weights: (0..c * k * k)
                .map(|i| ((i * 31 % 17) as f32) * 0.05 - 0.4)
                .collect(),
            heat_bias: 0.3,
            head: DescriptorHead {
                weights: (0..DESC_DIM * c * k * k)
                    .map(|i| ((i % 13) as f32) * 0.01)
                    .collect(),
                bias: vec![0.0; DESC_DIM],
                in_channels: c,
                kernel: k,
            },
        };
        let inp = TailInput {
            up: &up,
            skip: &skip,
            hp,
            wp,
        };
        let st = tail.stats(&inp, None);
        // The normalised features have zero mean and unit variance before PReLU.
        let (hd, wd) = (13, 11);
        let heat = tail.heatmap(&inp, &st, hd, wd, None);
        for y in 0..hd {
            for x in 0..wd {
                let mut want = f64::from(tail.heat_bias);
                for ch in 0..c {
                    for ky in 0..k {
                        for kx in 0..k {
                            let f = tail.feature_at(
                                &inp,
                                &st,
                                ch,
                                y as isize + ky as isize - 2,
                                x as isize + kx as isize - 2,
                            );
                            want +=
                                f64::from(tail.heat_weights[(ch * k + ky) * k + kx]) * f64::from(f);
                        }
                    }
                }
                let got = f64::from(heat[y * wd + x]);
                assert!((got - want).abs() < 1e-4, "({x},{y}): {got} vs {want}");
            }
        }
        // Descriptors at an interior and a corner peak.
        let peaks = [
            Peak {
                x: 6,
                y: 9,
                score: 1.0,
            },
            Peak {
                x: 0,
                y: 15,
                score: 1.0,
            },
        ];
        let d = tail.descriptors(&inp, &st, &peaks);
        for (i, pk) in peaks.iter().enumerate() {
            for o in [0, 17, DESC_DIM - 1] {
                let mut want = f64::from(tail.head.bias[o]);
                for ch in 0..c {
                    for ky in 0..k {
                        for kx in 0..k {
                            let f = tail.feature_at(
                                &inp,
                                &st,
                                ch,
                                pk.y as isize + ky as isize - 2,
                                pk.x as isize + kx as isize - 2,
                            );
                            want += f64::from(
                                tail.head.weights[o * c * k * k + (ch * k + ky) * k + kx],
                            ) * f64::from(f);
                        }
                    }
                }
                let got = f64::from(d[i * DESC_DIM + o]);
                assert!(
                    (got - want).abs() < 1e-4,
                    "peak {i} ch {o}: {got} vs {want}"
                );
            }
        }
        // Normalisation: the skip channel 0's features have mean ≈ 0 before
        // the activation (checked on the positive part + slope-scaled part).
        let mut s = 0f64;
        for r in 0..hp {
            for x in 0..wp {
                s += f64::from((skip[r * wp + x] - st.mean[cu]) * st.inv_std[cu]);
            }
        }
        assert!((s / (hp * wp) as f64).abs() < 1e-5);
    }
}
