use super::*;
use crate::kitti::TrackingDataset;

/// Writes `n` frames of 32×20 into `dir`, as PNG or JPEG, named `img_NN.ext`.
fn write_frames(dir: &Path, n: usize, jpeg: bool) {
    std::fs::create_dir_all(dir).unwrap();
    for i in 0..n {
        let image = image::RgbImage::from_fn(32, 20, |x, y| {
            image::Rgb([(x * 8) as u8, (y * 12) as u8, i as u8 * 50])
        });
        let (ext, format) = if jpeg {
            ("jpg", image::ImageFormat::Jpeg)
        } else {
            ("png", image::ImageFormat::Png)
        };
        image
            .save_with_format(dir.join(format!("img_{i:02}.{ext}")), format)
            .unwrap();
    }
}

fn options(dir: &Path, boxes: &str, format: BoxFormat) -> ImportOptions {
    let path = dir.join(match format {
        BoxFormat::Mot => "boxes.txt",
        BoxFormat::Coco => "boxes.json",
    });
    std::fs::write(&path, boxes).unwrap();
    ImportOptions {
        images: dir.join("frames"),
        boxes: path,
        format,
        camera: Some(CameraSource::Intrinsics(Intrinsics {
            fx: 40.0,
            fy: 41.0,
            cx: 16.0,
            cy: 10.0,
        })),
        out: dir.join("dataset"),
        class: None,
    }
}

#[test]
fn mot_boxes_and_jpeg_frames_import_into_a_dataset_every_stage_reads() {
    let dir = tempfile::tempdir().unwrap();
    write_frames(&dir.path().join("frames"), 3, true);
    let mot = "1,1,2,3,10,8,1,1,1\n1,2,20,5,30,8,0.8\n3,1,4,3,10,8,1\n";
    let mut opts = options(dir.path(), mot, BoxFormat::Mot);
    opts.class = Some(ObjectClass::Van);
    let report = import(&opts).unwrap();
    assert_eq!(
        (report.frames, report.boxes, report.tracks),
        (3, 3, 2),
        "{report}"
    );
    let dataset = TrackingDataset::open(&opts.out).unwrap();
    assert_eq!(dataset.sequence_names(), vec![IMPORTED_SEQUENCE.to_owned()]);
    let seq = dataset.load_sequence(IMPORTED_SEQUENCE).unwrap();
    assert_eq!(
        seq.frames.iter().map(|f| f.index).collect::<Vec<_>>(),
        vec![0, 1, 2]
    );
    assert!(seq.frames[0].image_path.ends_with("000000.jpg"));
    assert_eq!(
        std::fs::read(&seq.frames[2].image_path).unwrap(),
        std::fs::read(dir.path().join("frames/img_02.jpg")).unwrap()
    );
    assert_eq!((seq.camera.width, seq.camera.height), (32, 20));
    assert_eq!((seq.camera.intrinsics.fx, seq.camera.intrinsics.cy), (40.0, 10.0));
    assert_eq!(seq.labels.len(), 3);
    assert_eq!(
        seq.labels_in_frame(0)[0].object.bbox,
        Box2d::new(2.0, 3.0, 12.0, 11.0)
    );
    // The box 20 + 30 px wide is clipped to the 32-px image.
    assert_eq!(seq.labels_in_frame(0)[1].object.bbox.x2, 31.0);
    assert_eq!(seq.labels_in_frame(2)[0].track_id, 1);
    assert!(
        seq.labels
            .iter()
            .all(|l| l.object.class == ObjectClass::Van && !l.object.has_3d())
    );
    // The frames decode (the `jpeg` feature is on).
    assert_eq!(image::open(&seq.frames[1].image_path).unwrap().width(), 32);
    // No temporary folder is left beside the dataset.
    let left: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains(".tmp"))
        .collect();
    assert!(left.is_empty(), "{left:?}");
}

#[test]
fn coco_boxes_with_and_without_track_ids_import_with_their_classes() {
    let dir = tempfile::tempdir().unwrap();
    write_frames(&dir.path().join("frames"), 2, false);
    let coco = r#"{"images": [{"id": 1, "file_name": "img_00.png"}, {"id": 2, "file_name": "img_01.png"}],
 "annotations": [
  {"id": 10, "image_id": 2, "category_id": 3, "bbox": [1, 1, 5, 5], "track_id": 7},
  {"id": 11, "image_id": 1, "category_id": 1, "bbox": [2, 2, 6, 6]},
  {"id": 12, "image_id": 1, "category_id": 3, "bbox": [8, 2, 6, 6]}
 ],
 "categories": [{"id": 1, "name": "person"}, {"id": 3, "name": "car"}]}"#;
    let opts = options(dir.path(), coco, BoxFormat::Coco);
    let report = import(&opts).unwrap();
    assert_eq!((report.boxes, report.tracks), (3, 1), "{report}");
    let seq = TrackingDataset::open(&opts.out)
        .unwrap()
        .load_sequence(IMPORTED_SEQUENCE)
        .unwrap();
    assert!(seq.frames[0].image_path.ends_with("000000.png"));
    let frame0 = seq.labels_in_frame(0);
    assert_eq!(frame0.len(), 2);
    assert_eq!(
        (frame0[0].object.class.clone(), frame0[0].track_id),
        (ObjectClass::Pedestrian, -1)
    );
    assert_eq!(seq.labels_in_frame(1)[0].track_id, 7);

    // Only cars.
    let mut cars = options(dir.path(), coco, BoxFormat::Coco);
    cars.out = dir.path().join("cars");
    cars.class = Some(ObjectClass::Car);
    let report = import(&cars).unwrap();
    assert_eq!(report.boxes, 2);
    assert_eq!(report.skipped, vec![("Pedestrian".to_owned(), 1)]);
}

#[test]
fn a_failed_import_names_the_file_and_line_and_leaves_nothing() {
    let dir = tempfile::tempdir().unwrap();
    write_frames(&dir.path().join("frames"), 2, false);
    let opts = options(dir.path(), "1,1,2,3,10,8,1\n3,1,2,3,10,8,1\n", BoxFormat::Mot);
    let err = import(&opts).unwrap_err().to_string();
    assert!(
        err.contains("boxes.txt:2: field `frame`") && err.contains("2 images"),
        "{err}"
    );
    // A box outside the image, or of no area, is skipped and counted; a negative width is an error.
    let mut opts = options(
        dir.path(),
        "1,1,200,3,10,8,1\n1,2,2,3,0,8,1\n1,3,2,3,5,8,1\n",
        BoxFormat::Mot,
    );
    opts.out = dir.path().join("skipping");
    let report = import(&opts).unwrap();
    assert_eq!(report.boxes, 1);
    assert_eq!(report.skipped, vec![(EMPTY_BOXES.to_owned(), 2)]);
    let opts = options(dir.path(), "1,1,2,3,-10,8,1\n", BoxFormat::Mot);
    let err = import(&opts).unwrap_err().to_string();
    assert!(
        err.contains("boxes.txt:1: field `width`: -10 is negative"),
        "{err}"
    );
    assert!(!opts.out.exists());

    // A frame of another size is named, and no output or temporary folder stays.
    image::RgbImage::new(16, 16)
        .save(dir.path().join("frames/img_05.png"))
        .unwrap();
    let opts = options(dir.path(), "1,1,2,3,10,8,1\n", BoxFormat::Mot);
    let err = import(&opts).unwrap_err().to_string();
    assert!(err.contains("img_05.png") && err.contains("16×16"), "{err}");
    let names: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(!names.iter().any(|n| n.starts_with("dataset")), "{names:?}");
    std::fs::remove_file(dir.path().join("frames/img_05.png")).unwrap();

    // A failure while writing (the target's folder is a file) removes the temporary folder.
    std::fs::write(dir.path().join("blocker"), b"x").unwrap();
    let mut opts = options(dir.path(), "1,1,2,3,10,8,1\n", BoxFormat::Mot);
    opts.out = dir.path().join("blocker/dataset");
    assert!(import(&opts).is_err());

    // An existing output is refused; a missing camera too.
    let opts = options(dir.path(), "1,1,2,3,10,8,1\n", BoxFormat::Mot);
    import(&opts).unwrap();
    let err = import(&opts).unwrap_err().to_string();
    assert!(err.contains("already exists"), "{err}");
    let mut opts = options(dir.path(), "1,1,2,3,10,8,1\n", BoxFormat::Mot);
    opts.out = dir.path().join("other");
    opts.camera = None;
    let err = import(&opts).unwrap_err().to_string();
    assert!(err.contains("needs a camera"), "{err}");
    // A calibration file with a bad P2 is named with its line.
    let calib = dir.path().join("calib.txt");
    std::fs::write(&calib, "P2: 1 0 0\n").unwrap();
    let mut opts = options(dir.path(), "1,1,2,3,10,8,1\n", BoxFormat::Mot);
    opts.out = dir.path().join("other");
    opts.camera = Some(CameraSource::Calib(calib));
    let err = import(&opts).unwrap_err().to_string();
    assert!(err.contains("calib.txt:1: field `P2`"), "{err}");
}

#[test]
fn boxes_imported_into_a_raw_drive_land_in_its_label_file_and_a_raw_camera_file_is_a_camera() {
    let dir = tempfile::tempdir().unwrap();
    let drive = crate::kitti::raw::tests::write_raw_drive(dir.path(), false);
    let boxes = dir.path().join("mot.txt");
    std::fs::write(&boxes, "2,5,1,2,10,8,1\n").unwrap();
    let opts = ImportOptions {
        images: raw::raw_image_dir(&drive),
        boxes: boxes.clone(),
        format: BoxFormat::Mot,
        camera: None,
        out: drive.clone(),
        class: None,
    };
    let report = import(&opts).unwrap();
    assert_eq!(report.label_file, drive.join("label_02/0005.txt"));
    let seq = TrackingDataset::open(&drive)
        .unwrap()
        .load_sequence("0005")
        .unwrap();
    assert_eq!(seq.labels_in_frame(1)[0].track_id, 5);

    // The raw camera file alone gives the camera of a new dataset.
    let opts = ImportOptions {
        camera: Some(CameraSource::Calib(
            drive.parent().unwrap().join(raw::CAM_TO_CAM_FILE),
        )),
        out: dir.path().join("copy"),
        ..opts
    };
    import(&opts).unwrap();
    let copy = TrackingDataset::open(&opts.out)
        .unwrap()
        .load_sequence(IMPORTED_SEQUENCE)
        .unwrap();
    assert!((copy.camera.intrinsics.fx - 721.5377).abs() < 1e-6);
    assert!(
        (copy.camera.offset - seq.camera.offset).norm() < 1e-6,
        "{} vs {}",
        copy.camera.offset,
        seq.camera.offset
    );
}
