//! `issgeo reference build` and `issgeo reference info`: night-lights
//! references of any size and extent.

use std::path::PathBuf;

use anyhow::{Result, bail};
use issgeo::texture::build::{BuildOptions, BuildSource, build_reference, parse_bounds};
use issgeo::texture::{Reference, ReferenceOptions};

#[derive(clap::Args)]
pub struct ReferenceArgs {
    #[command(subcommand)]
    pub command: ReferenceCommand,
}

#[derive(clap::Subcommand)]
pub enum ReferenceCommand {
    /// Turn downloaded products into one tiled luminance COG with overviews
    /// (one input), or one COG each and a VRT over them, fine over coarse
    /// (several inputs; OUT must end in .vrt). Inputs: GeoTIFFs (any CRS GDAL
    /// can warp), plain images with their bounds (PATH@lon0,lat0,lon1,lat1, or
    /// none for a 2:1 global plate carrée), HDF5 products (NASA Black Marble
    /// VNP46A1–A4 h/v tiles: the radiance layer, placed by its attributes or
    /// its hHHvVV tile number).
    Build(BuildArgs),
    /// What a reference is and how issgeo reads it: size, extent, levels.
    Info(InfoArgs),
}

#[derive(clap::Args)]
pub struct BuildArgs {
    /// Output: a .tif (one input) or a .vrt (its COGs go to <stem>_cogs/).
    pub out: PathBuf,
    /// Input files; PATH@lon0,lat0,lon1,lat1 gives the bounds (degrees) of a
    /// file without georeferencing.
    #[arg(required = true)]
    pub inputs: Vec<String>,
    /// Bounds lon0,lat0,lon1,lat1 (degrees) of the one input without
    /// georeferencing (same as INPUT@bounds).
    #[arg(long, allow_hyphen_values = true)]
    pub bounds: Option<String>,
    /// HDF5 layer to read (default: the first radiance layer found, e.g.
    /// AllAngle_Composite_Snow_Free).
    #[arg(long)]
    pub layer: Option<String>,
    /// Lossy LERC compression: largest error per texel, in the output's
    /// linear luminance units (1 = white for colour inputs; radiance for
    /// HDF5). Default: lossless.
    #[arg(long)]
    pub max_error: Option<f64>,
    /// Keep the colour as 8-bit sRGB JPEG tiles of this quality (1–100),
    /// e.g. 80: a small reference to bundle or share. One colour input to
    /// a .tif.
    #[arg(long, conflicts_with = "max_error")]
    pub jpeg_quality: Option<u8>,
}

#[derive(clap::Args)]
pub struct InfoArgs {
    /// The reference (anything `[paths] texture` accepts).
    pub reference: PathBuf,
}

pub fn run(a: ReferenceArgs) -> Result<()> {
    match a.command {
        ReferenceCommand::Build(b) => build(b),
        ReferenceCommand::Info(i) => info(i),
    }
}

fn build(a: BuildArgs) -> Result<()> {
    let mut sources = a
        .inputs
        .iter()
        .map(|s| BuildSource::parse(s))
        .collect::<issgeo::Result<Vec<_>>>()?;
    if let Some(b) = &a.bounds {
        let bounds = parse_bounds(b)?;
        let without: Vec<usize> = (0..sources.len())
            .filter(|&i| sources[i].bounds_deg.is_none())
            .collect();
        if sources.len() != 1 && without.len() != 1 {
            bail!(
                "--bounds applies to one input; give several as PATH@lon0,lat0,lon1,lat1 instead"
            );
        }
        sources[without[0]].bounds_deg = Some(bounds);
    }
    let tty = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let bar = crate::common::progress_bar();
    let mut last = String::new();
    let t = std::time::Instant::now();
    let opts = BuildOptions {
        layer: a.layer.clone(),
        max_error: a.max_error,
        jpeg_quality: a.jpeg_quality,
    };
    let r = build_reference(&sources, &a.out, &opts, &mut |frac, msg| {
        bar.set_position((1000.0 * frac).round() as u64);
        bar.set_message(msg.to_string());
        // Without a terminal: one line per step (not per strip).
        let step = msg.split(" (").next().unwrap_or(msg);
        if !tty && step != last {
            println!("[{:5.1}%] {step}", 100.0 * frac);
            last = step.to_string();
        }
        true
    });
    bar.finish_and_clear();
    let r = r?;
    for (input, cog, w, h, d) in &r.cogs {
        println!(
            "{}  →  {} ({w}×{h}, {:.5}° ≈ {:.0} m)",
            input.display(),
            cog.display(),
            d,
            d.to_radians() * 6_371_000.0
        );
    }
    println!(
        "reference       {} in {:.1} s — give it to [paths] texture",
        r.reference.display(),
        t.elapsed().as_secs_f64()
    );
    Ok(())
}

fn info(a: InfoArgs) -> Result<()> {
    let r = Reference::open_with(&a.reference, &ReferenceOptions::default())?;
    let e = r.extent();
    println!("reference       {}", a.reference.display());
    match r.info() {
        Some(i) => {
            println!(
                "raster          {}×{} px, {} ({:?}, {}), {} overview level(s)",
                i.width, i.height, i.driver, i.layout, i.data_type, i.overviews
            );
            if i.assumed_global {
                println!("placement       no georeferencing: taken as global plate carrée");
            }
        }
        None => println!(
            "raster          {}×{} px, decoded whole (plain 2:1 image)",
            e.width, e.height
        ),
    }
    println!(
        "extent          lon {:.4}..{:.4}°, lat {:.4}..{:.4}°, texel {:.5}° ≈ {:.0} m",
        e.lon_west_rad.to_degrees(),
        (e.lon_west_rad + e.lon_span_rad).to_degrees(),
        e.lat_south_rad().to_degrees(),
        e.lat_north_rad.to_degrees(),
        e.dlat_rad().to_degrees(),
        e.dlat_rad() * 6_371_000.0
    );
    let c = r.coarse_global();
    println!(
        "coarse level    {} ({}×{} texels of {:.4}°, kept in memory){}",
        r.coarse_level(),
        c.width(),
        c.height(),
        c.texel_rad().to_degrees(),
        if r.coarse_level() == 0 {
            ": the whole reference"
        } else {
            "; finer levels are read per frame"
        }
    );
    println!("black level     {:.5} (linear luminance)", r.black_level());
    Ok(())
}
