//! `ba2det-cli import`: a folder of frames plus 2D boxes (MOT text or COCO JSON) → a dataset in the KITTI
//! tracking layout that every stage reads (`ba2det_data::import`, whose docs give the layout written), or the
//! box file of a KITTI raw drive when `--out` is one.

use std::path::PathBuf;

use anyhow::Context;
use ba2det_data::import::{BoxFormat, CameraSource, ImportOptions, import};
use ba2det_data::kitti::ObjectClass;
use ba2det_geom::Intrinsics;

/// The box file's format.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// MOT Challenge text: frame,id,left,top,width,height,conf,… (frames from 1).
    Mot,
    /// COCO-style JSON: images, annotations (bbox, optional track_id), categories.
    Coco,
}

/// Arguments of `ba2det-cli import`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The folder of frames (PNG or JPEG), in file-name order.
    #[arg(long)]
    pub images: PathBuf,
    /// The 2D boxes.
    #[arg(long)]
    pub boxes: PathBuf,
    /// The box file's format; by default COCO for a `.json` file, MOT otherwise.
    #[arg(long, value_enum)]
    pub format: Option<Format>,
    /// A KITTI tracking calibration file (P2) or a KITTI raw calib_cam_to_cam.txt (P_rect_02).
    #[arg(long, conflicts_with = "intrinsics")]
    pub calib: Option<PathBuf>,
    /// The camera as fx,fy,cx,cy in pixels.
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    pub intrinsics: Option<Vec<f64>>,
    /// The dataset folder to create (must not exist), or a KITTI raw drive folder to write the boxes of.
    #[arg(long)]
    pub out: PathBuf,
    /// MOT: the class of every box (default Car; a KITTI class or any open-set name, e.g. Object for
    /// class-agnostic boxes). COCO: import only this class (categories outside KITTI's keep their own name).
    #[arg(long)]
    pub class: Option<String>,
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let camera = match (&args.calib, &args.intrinsics) {
        (Some(path), _) => Some(CameraSource::Calib(path.clone())),
        (None, Some(k)) => match k[..] {
            [fx, fy, cx, cy] => Some(CameraSource::Intrinsics(Intrinsics { fx, fy, cx, cy })),
            _ => anyhow::bail!("--intrinsics takes fx,fy,cx,cy (4 numbers), got {k:?}"),
        },
        (None, None) => None,
    };
    let class = match &args.class {
        Some(name) => Some(ba2det_data::import::class_of_category(name).with_context(|| {
            format!(
                "--class: {}",
                ObjectClass::name_error(name).unwrap_or_else(|| format!("{name:?} is no class name"))
            )
        })?),
        None => None,
    };
    let format = match args.format {
        Some(Format::Mot) => BoxFormat::Mot,
        Some(Format::Coco) => BoxFormat::Coco,
        None => BoxFormat::from_path(&args.boxes),
    };
    let options = ImportOptions {
        images: args.images,
        boxes: args.boxes,
        format,
        camera,
        out: args.out,
        class,
    };
    // The error names the file and line already: printed alone it stays one line.
    let report = import(&options)?;
    println!("{report}");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser, Debug)]
    struct Command {
        #[command(flatten)]
        args: Args,
    }

    #[test]
    fn intrinsics_are_four_comma_separated_numbers() {
        let parsed = Command::try_parse_from([
            "import",
            "--images",
            "f",
            "--boxes",
            "b.txt",
            "--out",
            "o",
            "--intrinsics",
            "721.5,721.5,609.6,172.9",
        ])
        .unwrap();
        assert_eq!(parsed.args.intrinsics, Some(vec![721.5, 721.5, 609.6, 172.9]));
        let three = Command::try_parse_from([
            "import",
            "--images",
            "f",
            "--boxes",
            "b.txt",
            "--out",
            "o",
            "--intrinsics",
            "1,2,3",
        ])
        .unwrap();
        let err = run(three.args).unwrap_err().to_string();
        assert!(err.contains("4 numbers"), "{err}");
        let both = Command::try_parse_from([
            "import",
            "--images",
            "f",
            "--boxes",
            "b",
            "--out",
            "o",
            "--intrinsics",
            "1,2,3,4",
            "--calib",
            "c",
        ]);
        assert!(both.is_err());
    }
}
