//! Locating, verifying and loading the ONNX models. This file and
//! `mod.rs` are the only places of the crate that know about tract.
//!
//! A model file is accepted when its sha256 is one of the shipped files, or
//! otherwise when its input/output signature (names, element types, ranks,
//! descriptor width) is the one the pipeline needs, so users can point the
//! configuration at re-exports of the same networks.
//!
//! The detector graph is rewritten at load time ("split descriptor head"):
//! the last convolution of DISK produces 129 channels (128 descriptor + 1
//! heatmap) over the full image, which is ~80 % of the network's
//! multiply-adds and, at 1024², a 512 MB output. The rewritten graph keeps only
//! the heatmap channel of that convolution and outputs its input feature map
//! instead; the 128 descriptor channels are then computed in Rust at the
//! keypoints only (see `detect::sample_head`). The maths is unchanged.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use sha2::{Digest, Sha256};
use tract_onnx::pb;
use tract_onnx::prelude::*;

use super::tail::FusedTail;
use crate::error::{Error, Result};

/// File name of the default detector (DISK, dense outputs).
pub const DETECTOR_FILE: &str = "disk_dense.onnx";
/// File name of the default matcher (LightGlue for DISK, fp16 weights).
pub const MATCHER_FILE: &str = "lightglue_disk_fp16w.onnx";
/// Width of a DISK descriptor.
pub const DESC_DIM: usize = 128;

/// The files whose content is known (name, bytes, sha256). The fp32 LightGlue
/// is not shipped (45 MB) but is accepted by hash.
const KNOWN_FILES: &[(&str, u64, &str)] = &[
    (
        "disk_dense.onnx",
        4_395_273,
        "ff7f95449b00117c94045894e64652b2dc3f7f7bff44d23d282b61ce7c083e49",
    ),
    (
        "lightglue_disk_fp16w.onnx",
        23_005_716,
        "880e1eae9207ceba1aff5fa3e7a2a847b6ab2813cc825ecbe4d2866205692044",
    ),
    (
        "lightglue_disk.onnx",
        45_614_290,
        "cd14956c86994019baa812eb22dd4866b5b39cc5254605e34c3d1e66d5fa05e4",
    ),
];

/// ONNX `TensorProto.DataType` codes used here.
const ONNX_FLOAT: i32 = 1;
const ONNX_INT64: i32 = 7;

/// What a model file must look like: (name, ONNX element type, rank) of each
/// input and output, in order.
struct Signature {
    what: &'static str,
    inputs: &'static [(&'static str, i32, usize)],
    outputs: &'static [(&'static str, i32, usize)],
}

const DETECTOR_SIGNATURE: Signature = Signature {
    what: "detector (DISK dense)",
    inputs: &[("image", ONNX_FLOAT, 4)],
    outputs: &[("heatmap", ONNX_FLOAT, 4), ("descriptors", ONNX_FLOAT, 4)],
};

const MATCHER_SIGNATURE: Signature = Signature {
    what: "matcher (LightGlue for DISK)",
    inputs: &[
        ("kpts0", ONNX_FLOAT, 3),
        ("kpts1", ONNX_FLOAT, 3),
        ("desc0", ONNX_FLOAT, 3),
        ("desc1", ONNX_FLOAT, 3),
    ],
    outputs: &[
        ("scores", ONNX_FLOAT, 3),
        ("matches0", ONNX_INT64, 2),
        ("mscores0", ONNX_FLOAT, 2),
    ],
};

/// How a model file was recognised.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ModelOrigin {
    /// Byte-identical to a shipped/known file of this name.
    Known(&'static str),
    /// Unknown content whose signature matched (sha256 given).
    Custom { sha256: String },
}

/// The folder the default models are looked up in: `$ISSGEO_MODELS`, else a
/// `models/` folder beside the executable or up to three folders above it,
/// else the repository's `models/` (known at compile time).
pub fn default_models_dir() -> PathBuf {
    if let Some(p) = std::env::var_os("ISSGEO_MODELS") {
        return PathBuf::from(p);
    }
    if let Ok(exe) = std::env::current_exe() {
        for dir in exe.ancestors().skip(1).take(4) {
            let cand = dir.join("models");
            if cand.join(DETECTOR_FILE).is_file() {
                return cand;
            }
        }
    }
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join("models")
}

fn model_err(path: &Path, message: impl Into<String>) -> Error {
    Error::Model {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

fn tract_err(path: &Path, stage: &str, e: impl std::fmt::Display) -> Error {
    model_err(path, format!("{stage}: {e:#}"))
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Reads a model file and checks it is a usable ONNX model of the given
/// signature. Returns the decoded protobuf and how it was recognised.
fn read_and_verify(path: &Path, sig: &Signature) -> Result<(pb::ModelProto, ModelOrigin)> {
    let bytes = std::fs::read(path).map_err(|e| {
        if e.kind() == std::io::ErrorKind::NotFound {
            model_err(
                path,
                format!(
                    "{} model file not found (the default models live in the repository's \
                     models/ folder; set ISSGEO_MODELS or the matcher configuration to another folder or file)",
                    sig.what
                ),
            )
        } else {
            Error::io(path, e)
        }
    })?;
    if bytes.is_empty() {
        return Err(model_err(path, "empty file (0 bytes)"));
    }
    let sha = hex(&Sha256::digest(&bytes));
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
    let origin = match KNOWN_FILES.iter().find(|(_, _, h)| *h == sha) {
        Some((known, _, _)) => ModelOrigin::Known(known),
        None => ModelOrigin::Custom {
            sha256: sha.clone(),
        },
    };
    // A file named like a shipped one but with other content is most often a
    // truncated download or copy: say so up front.
    let size_hint = match (&origin, KNOWN_FILES.iter().find(|(n, _, _)| *n == name)) {
        (ModelOrigin::Custom { .. }, Some((_, size, _))) => format!(
            " (its sha256 {sha} is not the shipped file's; {} bytes instead of {size}: truncated or modified copy?)",
            bytes.len()
        ),
        _ => String::new(),
    };
    let proto = onnx()
        .proto_model_for_read(&mut bytes.as_slice())
        .map_err(|e| {
            model_err(
                path,
                format!(
                    "not a readable ONNX protobuf ({} bytes){size_hint}: {e:#}",
                    bytes.len()
                ),
            )
        })?;
    let graph = proto
        .graph
        .as_ref()
        .ok_or_else(|| model_err(path, format!("ONNX file without a graph{size_hint}")))?;
    check_signature(path, graph, sig).map_err(|e| match e {
        Error::Model { path, message } => Error::Model {
            path,
            message: format!("{message}{size_hint}"),
        },
        other => other,
    })?;
    Ok((proto, origin))
}

/// (element type, dims) of a value info; dims are `Some(n)` when static.
fn value_type(v: &pb::ValueInfoProto) -> Option<(i32, Vec<Option<i64>>)> {
    let pb::type_proto::Value::TensorType(t) = v.r#type.as_ref()?.value.as_ref()?;
    let dims = t
        .shape
        .as_ref()
        .map(|s| {
            s.dim
                .iter()
                .map(|d| match d.value {
                    Some(pb::tensor_shape_proto::dimension::Value::DimValue(n)) => Some(n),
                    _ => None,
                })
                .collect()
        })
        .unwrap_or_default();
    Some((t.elem_type, dims))
}

fn describe(vs: &[pb::ValueInfoProto]) -> String {
    vs.iter()
        .map(|v| match value_type(v) {
            Some((t, d)) => format!("{} (type {t}, rank {})", v.name, d.len()),
            None => format!("{} (no tensor type)", v.name),
        })
        .collect::<Vec<_>>()
        .join(", ")
}

fn check_signature(path: &Path, g: &pb::GraphProto, sig: &Signature) -> Result<()> {
    let initialisers: std::collections::HashSet<&str> =
        g.initializer.iter().map(|t| t.name.as_str()).collect();
    // Old exporters list initialisers among the inputs; they are not inputs.
    let inputs: Vec<pb::ValueInfoProto> = g
        .input
        .iter()
        .filter(|v| !initialisers.contains(v.name.as_str()))
        .cloned()
        .collect();
    let expect = |list: &[(&str, i32, usize)]| {
        list.iter()
            .map(|(n, t, r)| format!("{n} (type {t}, rank {r})"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let matches = |have: &[pb::ValueInfoProto], want: &[(&str, i32, usize)]| {
        have.len() == want.len()
            && have.iter().zip(want).all(|(v, (n, t, r))| {
                v.name == *n && value_type(v).is_some_and(|(vt, d)| vt == *t && d.len() == *r)
            })
    };
    if !matches(&inputs, sig.inputs) || !matches(&g.output, sig.outputs) {
        return Err(model_err(
            path,
            format!(
                "wrong signature for a {}: expected inputs [{}] and outputs [{}], found inputs [{}] and outputs [{}]",
                sig.what,
                expect(sig.inputs),
                expect(sig.outputs),
                describe(&inputs),
                describe(&g.output)
            ),
        ));
    }
    // The descriptor width is fixed by the pipeline (DISK: 128).
    let width_ok = match sig.inputs[0].0 {
        "image" => g.output.get(1).and_then(value_type).is_some_and(|(_, d)| {
            d.get(1)
                .copied()
                .flatten()
                .is_none_or(|c| c == DESC_DIM as i64)
        }),
        _ => inputs.get(2).and_then(value_type).is_some_and(|(_, d)| {
            d.get(2)
                .copied()
                .flatten()
                .is_none_or(|c| c == DESC_DIM as i64)
        }),
    };
    if !width_ok {
        return Err(model_err(
            path,
            format!("the {} does not use {DESC_DIM}-wide descriptors", sig.what),
        ));
    }
    Ok(())
}

/// The descriptor convolution that was cut out of the detector graph, to be
/// evaluated at keypoints only: `desc[o] = bias[o] + Σ weights[o, c, ky, kx] ·
/// features[c, y + ky − pad, x + kx − pad]` (ONNX cross-correlation).
#[derive(Debug, Clone)]
pub(crate) struct DescriptorHead {
    /// Row-major `[DESC_DIM, in_channels · kernel · kernel]`.
    pub weights: Vec<f32>,
    pub bias: Vec<f32>,
    pub in_channels: usize,
    pub kernel: usize,
}

/// How the detector graph is run (see [`super::DetectorGraph`]).
pub(crate) enum DetectorMode {
    /// The graph as in the file: dense heatmap and descriptors.
    Dense,
    /// Last convolution cut to its heatmap channel; the graph also outputs
    /// that convolution's input; descriptors from [`DescriptorHead`].
    SplitHead(DescriptorHead),
    /// The graph stops before the last U-Net level, which
    /// [`FusedTail`] evaluates.
    Fused(FusedTail),
}

/// A loaded detector: the (possibly rewritten) graph and one optimised plan
/// per padded input size.
pub(crate) struct Detector {
    pub path: PathBuf,
    pub origin: ModelOrigin,
    proto: pb::ModelProto,
    pub mode: DetectorMode,
    plans: Mutex<HashMap<(usize, usize), Arc<TypedRunnableModel>>>,
}

/// Raw detector outputs for one padded image of `hp × wp` pixels, by mode:
/// Dense: heatmap `[1,1,hp,wp]`, descriptors `[1,128,hp,wp]`; SplitHead:
/// heatmap, head input `[1,C,hp,wp]`; Fused: `U` `[1,Cu,hp/2,wp/2]`, `S`
/// `[1,Cs,hp,wp]`.
pub(crate) struct DetectorOutput {
    pub first: Tensor,
    pub second: Tensor,
}

/// Plans kept per detector (one per padded image size).
const MAX_CACHED_PLANS: usize = 8;

impl Detector {
    /// Loads and verifies the file, then rewrites the graph for `want`
    /// (falling back to the next simpler mode when the graph is not shaped
    /// as expected: Fused → SplitHead → Dense).
    pub fn load(path: &Path, want: super::DetectorGraph) -> Result<Detector> {
        use super::DetectorGraph as G;
        let (proto, origin) = read_and_verify(path, &DETECTOR_SIGNATURE)?;
        let fused = match want {
            G::Fused => split_tail(&proto),
            _ => None,
        };
        let (proto, mode) = match fused {
            Some((p, t)) => (p, DetectorMode::Fused(t)),
            None => match want {
                G::Fused | G::SplitHead => match split_descriptor_head(&proto) {
                    Some((p, h)) => (p, DetectorMode::SplitHead(h)),
                    None => (proto, DetectorMode::Dense),
                },
                G::Dense => (proto, DetectorMode::Dense),
            },
        };
        Ok(Detector {
            path: path.to_path_buf(),
            origin,
            proto,
            mode,
            plans: Mutex::new(HashMap::new()),
        })
    }

    /// Which graph is run.
    pub fn graph(&self) -> super::DetectorGraph {
        match self.mode {
            DetectorMode::Dense => super::DetectorGraph::Dense,
            DetectorMode::SplitHead(_) => super::DetectorGraph::SplitHead,
            DetectorMode::Fused(_) => super::DetectorGraph::Fused,
        }
    }

    /// The optimised plan for a padded input of `hp × wp` pixels (built on
    /// first use; tract is ~4× slower with symbolic image sizes).
    fn plan(&self, hp: usize, wp: usize) -> Result<Arc<TypedRunnableModel>> {
        let mut plans = self
            .plans
            .lock()
            .map_err(|_| model_err(&self.path, "plan cache poisoned by an earlier panic"))?;
        if let Some(p) = plans.get(&(hp, wp)) {
            return Ok(p.clone());
        }
        let plan = onnx()
            .model_for_proto_model(&self.proto)
            .map_err(|e| tract_err(&self.path, "translating the ONNX graph", e))?
            .with_input_fact(
                0,
                InferenceFact::dt_shape(f32::datum_type(), [1, 3, hp, wp]),
            )
            .map_err(|e| tract_err(&self.path, "setting the input size", e))?
            .into_optimized()
            .map_err(|e| tract_err(&self.path, &format!("optimising for {wp}x{hp} px"), e))?
            .into_runnable()
            .map_err(|e| tract_err(&self.path, "building the plan", e))?;
        if plans.len() >= MAX_CACHED_PLANS {
            plans.clear();
        }
        plans.insert((hp, wp), plan.clone());
        Ok(plan)
    }

    /// Runs the network on a `[1, 3, hp, wp]` RGB/255 image.
    pub fn run(
        &self,
        image: Vec<f32>,
        hp: usize,
        wp: usize,
        executor: &multithread::Executor,
    ) -> Result<DetectorOutput> {
        let plan = self.plan(hp, wp)?;
        let input = Tensor::from_shape(&[1, 3, hp, wp], &image)
            .map_err(|e| tract_err(&self.path, "building the input tensor", e))?;
        drop(image);
        let mut out = multithread::multithread_tract_scope(executor.clone(), || {
            plan.run(tvec![input.into_tvalue()])
        })
        .map_err(|e| tract_err(&self.path, "running the detector", e))?;
        if out.len() != 2 {
            return Err(model_err(
                &self.path,
                "the detector did not return 2 outputs",
            ));
        }
        let second = out.remove(1).into_tensor();
        let first = out.remove(0).into_tensor();
        let (a, b) = (first.shape(), second.shape());
        let want: ([usize; 4], [usize; 4]) = match &self.mode {
            DetectorMode::Dense => ([1, 1, hp, wp], [1, DESC_DIM, hp, wp]),
            DetectorMode::SplitHead(h) => ([1, 1, hp, wp], [1, h.in_channels, hp, wp]),
            DetectorMode::Fused(t) => (
                [1, t.up_channels, hp / 2, wp / 2],
                [1, t.skip_channels, hp, wp],
            ),
        };
        if a != want.0 || b != want.1 {
            return Err(model_err(
                &self.path,
                format!(
                    "unexpected output shapes {a:?} and {b:?} for a {wp}x{hp} input (expected {:?} and {:?})",
                    want.0, want.1
                ),
            ));
        }
        Ok(DetectorOutput { first, second })
    }

    /// Per-op timing of one run (see [`profile_plan`]).
    pub fn profile(
        &self,
        image: &[f32],
        hp: usize,
        wp: usize,
        executor: &multithread::Executor,
    ) -> Result<String> {
        let plan = self.plan(hp, wp)?;
        let input = Tensor::from_shape(&[1, 3, hp, wp], image)
            .map_err(|e| tract_err(&self.path, "building the input tensor", e))?;
        profile_plan(&plan, tvec![input.into_tvalue()], executor)
            .map_err(|e| tract_err(&self.path, "profiling", e))
    }
}

/// A loaded LightGlue with symbolic keypoint counts (one plan for all sizes).
pub(crate) struct LightGlue {
    pub path: PathBuf,
    pub origin: ModelOrigin,
    plan: Arc<TypedRunnableModel>,
    /// Column log-softmaxes rewritten.
    pub rewritten: usize,
}

/// LightGlue outputs for N keypoints in image 0.
pub(crate) struct LightGlueOutput {
    /// Index into image 1 of the mutual best match, −1 when none.
    pub matches0: Vec<i64>,
    /// `exp(row max of the log assignment)` where mutual, else 0.
    pub mscores0: Vec<f32>,
    /// `[N+1, M+1]` log assignment (last row/column: dustbins), row-major.
    pub scores: Vec<f32>,
}

impl LightGlue {
    /// Loads, verifies and optimises LightGlue; with `rewrite`, applies
    /// [`rewrite_column_log_softmax`] first.
    pub fn load(path: &Path, rewrite: bool) -> Result<LightGlue> {
        let (mut proto, origin) = read_and_verify(path, &MATCHER_SIGNATURE)?;
        let rewritten = if rewrite {
            rewrite_column_log_softmax(&mut proto)
        } else {
            0
        };
        let plan = onnx()
            .model_for_proto_model(&proto)
            .map_err(|e| tract_err(path, "translating the ONNX graph", e))?
            .into_optimized()
            .map_err(|e| tract_err(path, "optimising", e))?
            .into_runnable()
            .map_err(|e| tract_err(path, "building the plan", e))?;
        Ok(LightGlue {
            path: path.to_path_buf(),
            origin,
            plan,
            rewritten,
        })
    }

    /// Per-op timing of one run (see [`profile_plan`]).
    pub fn profile(
        &self,
        kpts0: &[f32],
        desc0: &[f32],
        kpts1: &[f32],
        desc1: &[f32],
        executor: &multithread::Executor,
    ) -> Result<String> {
        let (n, m) = (kpts0.len() / 2, kpts1.len() / 2);
        let t = |shape: &[usize], data: &[f32]| {
            Tensor::from_shape(shape, data)
                .map(|t| t.into_tvalue())
                .map_err(|e| tract_err(&self.path, "building an input tensor", e))
        };
        let inputs = tvec![
            t(&[1, n, 2], kpts0)?,
            t(&[1, m, 2], kpts1)?,
            t(&[1, n, DESC_DIM], desc0)?,
            t(&[1, m, DESC_DIM], desc1)?,
        ];
        profile_plan(&self.plan, inputs, executor)
            .map_err(|e| tract_err(&self.path, "profiling", e))
    }

    /// Runs LightGlue on normalised keypoints (`[n, 2]` flattened) and
    /// L2-normalised descriptors (`[n, DESC_DIM]` flattened). Both sides need
    /// at least one keypoint.
    pub fn run(
        &self,
        kpts0: &[f32],
        desc0: &[f32],
        kpts1: &[f32],
        desc1: &[f32],
        executor: &multithread::Executor,
    ) -> Result<LightGlueOutput> {
        let n = kpts0.len() / 2;
        let m = kpts1.len() / 2;
        let t = |shape: &[usize], data: &[f32]| {
            Tensor::from_shape(shape, data)
                .map(|t| t.into_tvalue())
                .map_err(|e| tract_err(&self.path, "building an input tensor", e))
        };
        let inputs = tvec![
            t(&[1, n, 2], kpts0)?,
            t(&[1, m, 2], kpts1)?,
            t(&[1, n, DESC_DIM], desc0)?,
            t(&[1, m, DESC_DIM], desc1)?,
        ];
        let out = multithread::multithread_tract_scope(executor.clone(), || self.plan.run(inputs))
            .map_err(|e| tract_err(&self.path, "running LightGlue", e))?;
        if out.len() != 3 {
            return Err(model_err(&self.path, "LightGlue did not return 3 outputs"));
        }
        let view_err = |e| tract_err(&self.path, "reading an output", e);
        let scores = out[0].to_plain_array_view::<f32>().map_err(view_err)?;
        let matches0 = out[1].to_plain_array_view::<i64>().map_err(view_err)?;
        let mscores0 = out[2].to_plain_array_view::<f32>().map_err(view_err)?;
        if scores.shape() != [1, n + 1, m + 1] || matches0.len() != n || mscores0.len() != n {
            return Err(model_err(
                &self.path,
                format!(
                    "unexpected output shapes {:?}, {:?}, {:?} for N={n}, M={m}",
                    scores.shape(),
                    matches0.shape(),
                    mscores0.shape()
                ),
            ));
        }
        let matches0: Vec<i64> = matches0.iter().copied().collect();
        if let Some(bad) = matches0.iter().find(|&&j| j >= m as i64 || j < -1) {
            return Err(model_err(
                &self.path,
                format!("matches0 holds index {bad}, outside -1..{m}"),
            ));
        }
        Ok(LightGlueOutput {
            matches0,
            mscores0: mscores0.iter().copied().collect(),
            scores: scores.iter().copied().collect(),
        })
    }
}

/// Runs a plan once, timing every node, and returns a table of the op
/// kinds by total time (then the 12 slowest nodes). For profiling only.
pub(crate) fn profile_plan(
    plan: &Arc<TypedRunnableModel>,
    inputs: TVec<TValue>,
    executor: &multithread::Executor,
) -> TractResult<String> {
    use std::time::Instant;
    let mut per_node: Vec<(String, String, f64)> = Vec::new();
    let mut state = plan.spawn()?;
    let t0 = Instant::now();
    multithread::multithread_tract_scope(executor.clone(), || {
        state.run_plan_with_eval(inputs, |ctx, op_state, node, input| {
            let t = Instant::now();
            let r = tract_onnx::tract_core::plan::eval(ctx, op_state, node, input);
            let kind = node.op().name().to_string();
            per_node.push((
                kind,
                format!(
                    "{} [{}] -> {}",
                    node.name,
                    node.op().info().unwrap_or_default().join("; "),
                    node.outputs
                        .first()
                        .map(|o| format!("{:?}", o.fact))
                        .unwrap_or_default()
                ),
                t.elapsed().as_secs_f64(),
            ));
            r
        })
    })?;
    let total = t0.elapsed().as_secs_f64();
    let mut by_kind: HashMap<String, (f64, usize)> = HashMap::new();
    for (k, _, t) in &per_node {
        let e = by_kind.entry(k.clone()).or_default();
        e.0 += t;
        e.1 += 1;
    }
    let mut kinds: Vec<_> = by_kind.into_iter().collect();
    kinds.sort_by(|a, b| b.1.0.total_cmp(&a.1.0));
    let mut out = format!("total {total:.3} s wall over {} nodes\n", per_node.len());
    for (k, (t, n)) in kinds.iter().take(15) {
        out += &format!("  {:>8.3} s {:>5.1} % {n:>4}x {k}\n", t, 100.0 * t / total);
    }
    per_node.sort_by(|a, b| b.2.total_cmp(&a.2));
    out += "slowest nodes:\n";
    for (_, name, t) in per_node.iter().take(12) {
        let name: String = name.chars().take(150).collect();
        out += &format!("  {t:>8.4} s {name}\n");
    }
    Ok(out)
}

/// A thread pool shared by tract's matrix products and the Rust-side
/// detector tail (`rayon: None` and a single-thread executor for 1 thread).
pub(crate) struct Pool {
    pub executor: multithread::Executor,
    pub rayon: Option<Arc<rayon::ThreadPool>>,
}

impl Pool {
    pub fn new(threads: usize) -> Result<Pool> {
        if threads <= 1 {
            return Ok(Pool {
                executor: multithread::Executor::SingleThread,
                rayon: None,
            });
        }
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(|i| format!("issgeo-matcher-{i}"))
            .build()
            .map(Arc::new)
            .map_err(|e| Error::param("threads", format!("cannot start {threads} threads: {e}")))?;
        Ok(Pool {
            executor: multithread::Executor::MultiThread(pool.clone()),
            rayon: Some(pool),
        })
    }
}

// ---------------------------------------------------------------------------
// Graph rewrite of the detector.

/// An int64 list held by a `Constant` node or an initialiser named `name`.
fn const_i64(g: &pb::GraphProto, name: &str) -> Option<Vec<i64>> {
    let tensor = g
        .node
        .iter()
        .find(|n| n.op_type == "Constant" && n.output.first().is_some_and(|o| o == name))
        .and_then(|n| n.attribute.iter().find(|a| a.name == "value"))
        .and_then(|a| a.t.as_ref())
        .or_else(|| g.initializer.iter().find(|t| t.name == name))?;
    if tensor.data_type != ONNX_INT64 {
        return None;
    }
    if !tensor.int64_data.is_empty() {
        return Some(tensor.int64_data.clone());
    }
    if tensor.raw_data.len() % 8 != 0 {
        return None;
    }
    Some(
        tensor
            .raw_data
            .chunks_exact(8)
            .map(|c| i64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
            .collect(),
    )
}

/// The f32 values and dims of initialiser `name`.
fn initialiser_f32(g: &pb::GraphProto, name: &str) -> Option<(Vec<f32>, Vec<i64>)> {
    let t = g.initializer.iter().find(|t| t.name == name)?;
    if t.data_type != ONNX_FLOAT {
        return None;
    }
    let values: Vec<f32> = if !t.float_data.is_empty() {
        t.float_data.clone()
    } else {
        if t.raw_data.len() % 4 != 0 {
            return None;
        }
        t.raw_data
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect()
    };
    let count: i64 = t.dims.iter().product();
    (count == values.len() as i64).then(|| (values, t.dims.clone()))
}

/// Channel range `[start, end)` on axis 1 taken by a `Slice` node, clipped to
/// `channels`.
fn slice_channels(g: &pb::GraphProto, node: &pb::NodeProto, channels: i64) -> Option<(i64, i64)> {
    let starts = const_i64(g, node.input.get(1)?)?;
    let ends = const_i64(g, node.input.get(2)?)?;
    let axes = match node.input.get(3) {
        Some(a) if !a.is_empty() => const_i64(g, a)?,
        _ => vec![0],
    };
    if let Some(s) = node.input.get(4).filter(|s| !s.is_empty()) {
        if const_i64(g, s)? != [1] {
            return None;
        }
    }
    if starts.len() != 1 || ends.len() != 1 || axes != [1] || !(0..channels).contains(&starts[0]) {
        return None;
    }
    let end = ends[0].clamp(0, channels);
    (end > starts[0]).then_some((starts[0], end))
}

fn attr<'a>(n: &'a pb::NodeProto, name: &str) -> Option<&'a pb::AttributeProto> {
    n.attribute.iter().find(|a| a.name == name)
}

fn float_tensor(name: &str, dims: Vec<i64>, values: &[f32]) -> pb::TensorProto {
    pb::TensorProto {
        name: name.to_string(),
        dims,
        data_type: ONNX_FLOAT,
        raw_data: values.iter().flat_map(|v| v.to_le_bytes()).collect(),
        ..Default::default()
    }
}

/// The last convolution of DISK and the two slices that split its output.
struct HeadInfo {
    conv_ix: usize,
    heat_ix: usize,
    desc_ix: usize,
    /// Input channels, kernel size.
    cin: i64,
    k: i64,
    /// Heatmap channel weights `[cin·k·k]` and bias.
    heat_w: Vec<f32>,
    heat_b: f32,
    head: DescriptorHead,
}

/// Finds the convolution producing both `heatmap` and `descriptors`
/// (through `Slice`s on the channel axis): stride 1, dilation 1, group 1,
/// "same" padding, odd square kernel.
fn analyse_head(g: &pb::GraphProto) -> Option<HeadInfo> {
    let producer = |name: &str| {
        g.node
            .iter()
            .position(|n| n.output.iter().any(|o| o == name))
    };
    let heat_ix = producer("heatmap")?;
    let desc_ix = producer("descriptors")?;
    let (heat, desc) = (&g.node[heat_ix], &g.node[desc_ix]);
    if heat.op_type != "Slice"
        || desc.op_type != "Slice"
        || heat.input.first() != desc.input.first()
    {
        return None;
    }
    let joint = heat.input.first()?.clone();
    let consumers = g
        .node
        .iter()
        .filter(|n| n.input.iter().any(|i| *i == joint))
        .count();
    let conv_ix = producer(&joint)?;
    let conv = &g.node[conv_ix];
    if conv.op_type != "Conv" || consumers != 2 || conv.input.len() != 3 {
        return None;
    }
    let (w, wdims) = initialiser_f32(g, &conv.input[1])?;
    let (b, bdims) = initialiser_f32(g, &conv.input[2])?;
    let [cout, cin, kh, kw] = <[i64; 4]>::try_from(wdims).ok()?;
    if kh != kw || kh % 2 == 0 || bdims != [cout] {
        return None;
    }
    let k = kh;
    let ints_all =
        |name: &str, v: i64| attr(conv, name).is_none_or(|a| a.ints.iter().all(|&x| x == v));
    let group_ok = attr(conv, "group").is_none_or(|a| a.i == 1);
    let pad = (k - 1) / 2;
    let pad_ok = match attr(conv, "auto_pad").map(|a| a.s.as_slice()) {
        Some(b"SAME_UPPER") | Some(b"SAME_LOWER") => true,
        Some(b"NOTSET") | None => attr(conv, "pads").is_some_and(|a| a.ints == [pad; 4]),
        _ => false,
    };
    let kernel_ok = attr(conv, "kernel_shape").is_none_or(|a| a.ints == [k, k]);
    if !(ints_all("strides", 1) && ints_all("dilations", 1) && group_ok && pad_ok && kernel_ok) {
        return None;
    }
    let (h0, h1) = slice_channels(g, heat, cout)?;
    let (d0, d1) = slice_channels(g, desc, cout)?;
    if h1 - h0 != 1 || d1 - d0 != DESC_DIM as i64 {
        return None;
    }
    let per_out = (cin * k * k) as usize;
    let rows = |a: i64, z: i64| w[a as usize * per_out..z as usize * per_out].to_vec();
    Some(HeadInfo {
        conv_ix,
        heat_ix,
        desc_ix,
        cin,
        k,
        heat_w: rows(h0, h1),
        heat_b: b[h0 as usize],
        head: DescriptorHead {
            weights: rows(d0, d1),
            bias: b[d0 as usize..d1 as usize].to_vec(),
            in_channels: cin as usize,
            kernel: k as usize,
        },
    })
}

/// A float tensor value info without shape (tract infers it).
fn float_output(name: &str) -> pb::ValueInfoProto {
    pb::ValueInfoProto {
        name: name.to_string(),
        r#type: Some(pb::TypeProto {
            denotation: String::new(),
            value: Some(pb::type_proto::Value::TensorType(pb::type_proto::Tensor {
                elem_type: ONNX_FLOAT,
                shape: None,
            })),
        }),
        doc_string: String::new(),
    }
}

/// Drops the nodes that no graph output depends on.
fn prune(g: &mut pb::GraphProto) {
    let mut needed: std::collections::HashSet<String> =
        g.output.iter().map(|o| o.name.clone()).collect();
    let mut keep = vec![false; g.node.len()];
    // Nodes are topologically sorted in ONNX: one backward sweep suffices.
    for (i, n) in g.node.iter().enumerate().rev() {
        if n.output.iter().any(|o| needed.contains(o)) {
            keep[i] = true;
            needed.extend(n.input.iter().filter(|s| !s.is_empty()).cloned());
        }
    }
    let mut it = keep.iter();
    g.node.retain(|_| *it.next().unwrap_or(&false));
    let inits: std::collections::HashSet<String> =
        g.initializer.iter().map(|t| t.name.clone()).collect();
    g.initializer.retain(|t| needed.contains(&t.name));
    // Old IR versions also list initialisers among the inputs.
    g.input
        .retain(|v| needed.contains(&v.name) || !inits.contains(&v.name));
}

/// Rewrites the DISK graph so that its last convolution computes only the
/// heatmap channel and the graph outputs that convolution's input instead of
/// the dense descriptors. `None` when the graph is not shaped as expected
/// (the caller then runs the graph unchanged).
fn split_descriptor_head(proto: &pb::ModelProto) -> Option<(pb::ModelProto, DescriptorHead)> {
    let info = analyse_head(proto.graph.as_ref()?)?;
    let mut new = proto.clone();
    let g = new.graph.as_mut()?;
    let features = g.node[info.conv_ix].input[0].clone();
    let wname = "issgeo_heatmap_weight";
    let bname = "issgeo_heatmap_bias";
    g.initializer.push(float_tensor(
        wname,
        vec![1, info.cin, info.k, info.k],
        &info.heat_w,
    ));
    g.initializer
        .push(float_tensor(bname, vec![1], &[info.heat_b]));
    {
        let conv = &mut g.node[info.conv_ix];
        conv.input[1] = wname.to_string();
        conv.input[2] = bname.to_string();
        conv.output[0] = "heatmap".to_string();
    }
    let (first, second) = (
        info.heat_ix.max(info.desc_ix),
        info.heat_ix.min(info.desc_ix),
    );
    g.node.remove(first);
    g.node.remove(second);
    g.output = vec![float_output("heatmap"), float_output(&features)];
    prune(g);
    Some((new, info.head))
}

/// Rewrites every `LogSoftmax(axis = 1)` of `sim = MatMul(a, Transpose(b))`
/// (LightGlue's column-wise normalisation of the N×M similarity) as
/// `sim − lse`, where `lse[m] = logsumexp_n sim[n, m]` is computed row-wise
/// on `simT = MatMul(b, Transpose(a))` (stable: max, exp, sum, log). tract
/// runs a softmax over a non-contiguous axis very slowly (0.55 s of ~8 s at
/// 2048 keypoints) and folds an explicit Transpose back into it. Returns the
/// number of rewritten nodes.
fn rewrite_column_log_softmax(proto: &mut pb::ModelProto) -> usize {
    // ReduceMax takes `axes` as an attribute up to opset 17, ReduceSum as an
    // input from opset 13: rewrite only in that range.
    let opset = proto
        .opset_import
        .iter()
        .find(|o| o.domain.is_empty() || o.domain == "ai.onnx")
        .map_or(0, |o| o.version);
    if !(13..=17).contains(&opset) {
        return 0;
    }
    let Some(g) = proto.graph.as_mut() else {
        return 0;
    };
    // The producer of `name` among the nodes already emitted (ONNX nodes
    // are topologically sorted).
    fn producer<'a>(done: &'a [pb::NodeProto], name: &str) -> Option<&'a pb::NodeProto> {
        done.iter()
            .rev()
            .find(|n| n.output.iter().any(|o| o == name))
    }
    let mk =
        |op: &str, inputs: &[&str], output: &str, attrs: Vec<pb::AttributeProto>| pb::NodeProto {
            input: inputs.iter().map(|s| s.to_string()).collect(),
            output: vec![output.to_string()],
            name: output.to_string(),
            op_type: op.to_string(),
            attribute: attrs,
            ..Default::default()
        };
    let ints = |name: &str, v: Vec<i64>| pb::AttributeProto {
        name: name.to_string(),
        r#type: pb::attribute_proto::AttributeType::Ints as i32,
        ints: v,
        ..Default::default()
    };
    let int = |name: &str, v: i64| pb::AttributeProto {
        name: name.to_string(),
        r#type: pb::attribute_proto::AttributeType::Int as i32,
        i: v,
        ..Default::default()
    };
    let i64_tensor = |name: &str, v: &[i64]| pb::TensorProto {
        name: name.to_string(),
        dims: vec![v.len() as i64],
        data_type: ONNX_INT64,
        int64_data: v.to_vec(),
        ..Default::default()
    };
    let mut out_nodes = Vec::with_capacity(g.node.len());
    let mut inits = Vec::new();
    let mut count = 0;
    for n in std::mem::take(&mut g.node) {
        let is_col = n.op_type == "LogSoftmax"
            && attr(&n, "axis").is_some_and(|a| a.i == 1)
            && n.input.len() == 1;
        let pair = is_col
            .then(|| {
                let sim = producer(&out_nodes, &n.input[0])?;
                if sim.op_type != "MatMul" || sim.input.len() != 2 {
                    return None;
                }
                let t = producer(&out_nodes, &sim.input[1])?;
                let perm_ok = attr(t, "perm").is_some_and(|a| a.ints == [0, 2, 1]);
                (t.op_type == "Transpose" && perm_ok)
                    .then(|| (sim.input[0].clone(), t.input[0].clone()))
            })
            .flatten();
        let Some((a, b)) = pair else {
            out_nodes.push(n);
            continue;
        };
        let p = format!("issgeo_colls{count}");
        let name = |s: &str| format!("{p}_{s}");
        inits.push(i64_tensor(&name("axes"), &[2]));
        inits.push(i64_tensor(&name("row_shape"), &[1, 1, -1]));
        out_nodes.extend([
            mk(
                "Transpose",
                &[&a],
                &name("aT"),
                vec![ints("perm", vec![0, 2, 1])],
            ),
            mk("MatMul", &[&b, &name("aT")], &name("simT"), vec![]),
            mk(
                "ReduceMax",
                &[&name("simT")],
                &name("max"),
                vec![ints("axes", vec![2]), int("keepdims", 1)],
            ),
            mk(
                "Sub",
                &[&name("simT"), &name("max")],
                &name("shifted"),
                vec![],
            ),
            mk("Exp", &[&name("shifted")], &name("exp"), vec![]),
            mk(
                "ReduceSum",
                &[&name("exp"), &name("axes")],
                &name("sum"),
                vec![int("keepdims", 1)],
            ),
            mk("Log", &[&name("sum")], &name("log"), vec![]),
            mk("Add", &[&name("log"), &name("max")], &name("lse"), vec![]),
            mk(
                "Reshape",
                &[&name("lse"), &name("row_shape")],
                &name("lse_row"),
                vec![],
            ),
        ]);
        let mut sub = mk(
            "Sub",
            &[&n.input[0], &name("lse_row")],
            &n.output[0],
            vec![],
        );
        sub.name = name("out");
        out_nodes.push(sub);
        count += 1;
    }
    g.node = out_nodes;
    g.initializer.extend(inits);
    count
}

/// One float scalar held by a `Constant` node or an initialiser.
fn const_f32_scalar(g: &pb::GraphProto, name: &str) -> Option<f32> {
    let t = g
        .node
        .iter()
        .find(|n| n.op_type == "Constant" && n.output.first().is_some_and(|o| o == name))
        .and_then(|n| n.attribute.iter().find(|a| a.name == "value"))
        .and_then(|a| a.t.as_ref())
        .or_else(|| g.initializer.iter().find(|t| t.name == name))?;
    if t.data_type != ONNX_FLOAT {
        return None;
    }
    match (t.float_data.as_slice(), t.raw_data.as_slice()) {
        ([v], _) => Some(*v),
        ([], [a, b, c, d]) => Some(f32::from_le_bytes([*a, *b, *c, *d])),
        _ => None,
    }
}

/// A float list held by a `Constant` node or an initialiser.
fn const_f32(g: &pb::GraphProto, name: &str) -> Option<Vec<f32>> {
    let t = g
        .node
        .iter()
        .find(|n| n.op_type == "Constant" && n.output.first().is_some_and(|o| o == name))
        .and_then(|n| n.attribute.iter().find(|a| a.name == "value"))
        .and_then(|a| a.t.as_ref())
        .or_else(|| g.initializer.iter().find(|t| t.name == name))?;
    if t.data_type != ONNX_FLOAT {
        return None;
    }
    if !t.float_data.is_empty() {
        return Some(t.float_data.clone());
    }
    (t.raw_data.len() % 4 == 0).then(|| {
        t.raw_data
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect()
    })
}

/// Cuts the DISK graph before its last U-Net level
/// (`Concat(Resize×2(U), S)` → InstanceNorm → PReLU → last Conv), which
/// [`FusedTail`] evaluates instead; the graph then outputs `U` and `S`.
/// `None` when any part of that chain is not as expected.
fn split_tail(proto: &pb::ModelProto) -> Option<(pb::ModelProto, FusedTail)> {
    let g = proto.graph.as_ref()?;
    let info = analyse_head(g)?;
    let node_of = |name: &str| g.node.iter().find(|n| n.output.iter().any(|o| o == name));
    let op = |name: &str, kind: &str| node_of(name).filter(|n| n.op_type == kind);
    let conv = &g.node[info.conv_ix];
    let prelu = op(&conv.input[0], "PRelu")?;
    let slope = initialiser_f32(g, prelu.input.get(1)?)?.0;
    let div = op(&prelu.input[0], "Div")?;
    let sub = op(&div.input[0], "Sub")?;
    let sqrt = op(div.input.get(1)?, "Sqrt")?;
    let add = op(&sqrt.input[0], "Add")?;
    let (var_name, eps) = match (
        const_f32_scalar(g, &add.input[1]),
        const_f32_scalar(g, &add.input[0]),
    ) {
        (Some(e), _) => (&add.input[0], e),
        (None, Some(e)) => (&add.input[1], e),
        _ => return None,
    };
    let x_name = &sub.input[0];
    // Instance statistics: a mean over one spatial axis, then the other.
    let two_stage_mean = |out: &str| -> Option<String> {
        let outer = op(out, "ReduceMean")?;
        let inner = op(&outer.input[0], "ReduceMean")?;
        let axes = |n: &pb::NodeProto| attr(n, "axes").map(|a| a.ints.clone());
        let keep = |n: &pb::NodeProto| attr(n, "keepdims").is_none_or(|a| a.i == 1);
        let (ao, ai) = (axes(outer)?, axes(inner)?);
        let spatial = matches!(
            (ao.as_slice(), ai.as_slice()),
            ([2], [3]) | ([3], [2]) | ([2, 3], _)
        );
        (spatial && keep(outer) && keep(inner) && inner.input.len() == 1)
            .then(|| inner.input[0].clone())
    };
    if two_stage_mean(sub.input.get(1)?)? != *x_name {
        return None;
    }
    let sq = op(&two_stage_mean(var_name)?, "Mul")?;
    if sq.input != [sub.output[0].clone(), sub.output[0].clone()] {
        return None;
    }
    let concat = op(x_name, "Concat")?;
    if attr(concat, "axis").map(|a| a.i) != Some(1) || concat.input.len() != 2 {
        return None;
    }
    let resize_pos = concat
        .input
        .iter()
        .position(|i| op(i, "Resize").is_some())?;
    let resize = op(&concat.input[resize_pos], "Resize")?;
    let skip_name = concat.input[1 - resize_pos].clone();
    let up_name = resize.input.first()?.clone();
    let s_attr = |n: &str| attr(resize, n).map(|a| a.s.clone());
    let mode_ok = s_attr("mode").as_deref() == Some(b"linear");
    let coord_ok = s_attr("coordinate_transformation_mode").is_none_or(|m| m == b"half_pixel");
    let plain = attr(resize, "antialias").is_none_or(|a| a.i == 0)
        && attr(resize, "exclude_outside").is_none_or(|a| a.i == 0);
    let scales = resize.input.get(2).and_then(|n| const_f32(g, n));
    if !(mode_ok && coord_ok && plain && scales.as_deref() == Some(&[1.0, 1.0, 2.0, 2.0][..])) {
        return None;
    }
    // Channel counts from the convolutions that produce U and S.
    let out_channels = |name: &str| -> Option<usize> {
        let n = op(name, "Conv")?;
        Some(initialiser_f32(g, n.input.get(1)?)?.1.first().copied()? as usize)
    };
    let (up_channels, skip_channels) = (out_channels(&up_name)?, out_channels(&skip_name)?);
    let c = info.cin as usize;
    if up_channels + skip_channels != c || slope.len() != c {
        return None;
    }
    let tail = FusedTail {
        up_channels,
        skip_channels,
        up_first: resize_pos == 0,
        eps,
        slope,
        heat_weights: info.heat_w,
        heat_bias: info.heat_b,
        head: info.head,
    };
    let mut new = proto.clone();
    let g = new.graph.as_mut()?;
    g.output = vec![float_output(&up_name), float_output(&skip_name)];
    prune(g);
    Some((new, tail))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn repo_models() -> PathBuf {
        crate::testing::repo_root().join("models")
    }

    #[test]
    fn shipped_files_are_known_by_hash() {
        for f in [DETECTOR_FILE, MATCHER_FILE] {
            let sig = if f == DETECTOR_FILE {
                &DETECTOR_SIGNATURE
            } else {
                &MATCHER_SIGNATURE
            };
            let (_, origin) = read_and_verify(&repo_models().join(f), sig).unwrap();
            assert_eq!(origin, ModelOrigin::Known(f));
        }
    }

    #[test]
    fn detector_graph_is_split_at_the_last_convolution() {
        let (proto, _) =
            read_and_verify(&repo_models().join(DETECTOR_FILE), &DETECTOR_SIGNATURE).unwrap();
        let (new, head) = split_descriptor_head(&proto).expect("DISK graph not recognised");
        assert_eq!(head.kernel, 5);
        assert_eq!(head.in_channels, 80);
        assert_eq!(head.weights.len(), DESC_DIM * 80 * 25);
        assert_eq!(head.bias.len(), DESC_DIM);
        let g = new.graph.unwrap();
        assert_eq!(g.output.len(), 2);
        assert_eq!(g.output[0].name, "heatmap");
        assert!(g.node.iter().all(|n| n.op_type != "Slice"));
    }

    #[test]
    fn detector_graph_is_cut_before_the_last_level() {
        let (proto, _) =
            read_and_verify(&repo_models().join(DETECTOR_FILE), &DETECTOR_SIGNATURE).unwrap();
        let (new, tail) = split_tail(&proto).expect("DISK last level not recognised");
        assert_eq!(
            (tail.up_channels, tail.skip_channels, tail.up_first),
            (64, 16, true)
        );
        assert_eq!(tail.slope.len(), 80);
        assert!(tail.eps > 0.0 && tail.eps < 1e-3, "eps {}", tail.eps);
        let g = new.graph.unwrap();
        // The 129-channel convolution and the full-resolution Resize are gone.
        assert_eq!(g.node.iter().filter(|n| n.op_type == "Resize").count(), 3);
        assert_eq!(g.node.iter().filter(|n| n.op_type == "Conv").count(), 8);
        assert!(g.initializer.iter().all(|t| t.dims.first() != Some(&129)));
    }
}
