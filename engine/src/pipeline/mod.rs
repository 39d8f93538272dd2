//! The experiment pipeline (DESIGN §2): a configuration, an experiment
//! folder, and the stages that read the previous stages' files and write
//! their own atomically, frame by frame, recording a per-frame status.
//!
//! - [`config`]: `exp.toml`.
//! - [`layout`]: the folder, frame discovery, `status.json`.
//! - [`context`]: what every stage loads once (ephemeris, texture, Earth).
//! - [`stages`]: orient, simulate, match (GCPs), georef, eval.
//! - [`refine`]: VIIRS subset, optical flow, corrected GCPs, second georeferencing.
//! - [`qc`]: quality control of the georeferenced frames.

pub mod config;
pub mod context;
pub mod layout;
pub mod matching;
pub mod orient;
pub mod qc;
pub mod refine;
pub mod run;
pub mod stages;

pub use config::ExperimentConfig;
pub use layout::{Experiment, Frame, FrameId, FrameState, FrameStatus, StatusFile};
