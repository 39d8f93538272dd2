//! The `issgeo` command line.
//!
//! Degrees, kilometres and millimetres live here, at the edge; the library
//! works in SI units and radians.

mod common;
mod demo;
mod download;
mod exp;
mod info;
mod match_cmd;
mod orient;
mod reference;
mod refine;
mod render;
mod report;
mod solve;
mod synth;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "issgeo",
    version,
    about = "Georeference nighttime photographs taken from the ISS"
)]
struct Cli {
    /// Worker threads (default: all cores).
    #[arg(long, global = true)]
    jobs: Option<usize>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the pipeline on the sample bundled in data/ and say where the outputs are.
    Demo(demo::DemoArgs),
    /// Fetch photos MISSION-E-FIRST..LAST from the EOL archive (parallel
    /// with --jobs, retried, verified, complete files skipped).
    Download(download::DownloadArgs),
    /// Photo metadata, intrinsics, matched TLE and the ISS sub-point.
    Info(info::InfoArgs),
    /// Render the synthetic night view for a photo (or an explicit time and
    /// camera) and write the per-pixel lat/lon GeoTIFF.
    Render(render::RenderArgs),
    /// Estimate the camera pointing: of an experiment (EXP) or of one photo
    /// (--photo), coarse-to-fine search then least squares, cached.
    Orient(orient::OrientArgs),
    /// Blind pointing of one photo: ranked camera rotations from the photo,
    /// its EXIF and the ISS position alone (no search window).
    Solve(solve::SolveArgs),
    /// Night-lights references: build one from downloaded products (a tiled
    /// luminance COG with overviews, or a VRT of fine over coarse), or describe one.
    Reference(reference::ReferenceArgs),
    /// Synthetic timelapse of an experiment: sim/<id>_sim.png and track.csv.
    Simulate(exp::ExpArgs),
    /// A synthetic timelapse with known truth, as an experiment folder.
    Synth(synth::SynthArgs),
    /// Check-point errors (m) of an experiment's GCPs against its truth, by viewing angle.
    Eval(synth::EvalArgs),
    /// The documented experiment configuration (--explain), or check one.
    Config(exp::ConfigArgs),
    /// Learned matches (DISK + LightGlue): of an experiment (EXP: matches,
    /// camera fit and GCPs per frame) or of one photo and render.
    Match(match_cmd::MatchArgs),
    /// First georeferencing of an experiment: geo/<id>_rect.tif, .vrt, pixel mapping.
    Georef(exp::ExpArgs),
    /// VIIRS refinement of an experiment (paper §2.8): reference subsets, optical flow,
    /// corrected GCPs (gcps/<id>_corrected.points) and the second georeferencing (geo2/).
    Refine(exp::ExpArgs),
    /// Every stage of an experiment in order (orient, simulate, match, georef).
    Run(exp::ExpArgs),
    /// Quality control, mosaic (geo/mosaic.vrt), camera scene (scene/scene.json)
    /// and HTML report (report/index.html) from what the stages wrote.
    Report(report::ReportArgs),
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    if let Some(n) = cli.jobs {
        if let Err(e) = rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build_global()
        {
            eprintln!("issgeo: cannot set {n} threads: {e}");
            return std::process::ExitCode::from(2);
        }
    }
    let result = match cli.command {
        Command::Demo(a) => demo::run(a),
        Command::Download(a) => download::run(a, cli.jobs),
        Command::Info(a) => info::run(a),
        Command::Render(a) => render::run(a),
        Command::Orient(a) => orient::run(a),
        Command::Solve(a) => solve::run(a),
        Command::Reference(a) => reference::run(a),
        Command::Simulate(a) => exp::simulate(&a),
        Command::Config(a) => exp::config(&a),
        Command::Synth(a) => synth::run(a),
        Command::Eval(a) => synth::eval(a),
        Command::Match(a) => match_cmd::run(a, cli.jobs.unwrap_or(0)),
        Command::Georef(a) => exp::georef(&a),
        Command::Refine(a) => refine::run(&a),
        Command::Run(a) => match exp::run_all(&a) {
            Ok(code) => return code,
            Err(e) => Err(e),
        },
        Command::Report(a) => report::run(&a),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("issgeo: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
