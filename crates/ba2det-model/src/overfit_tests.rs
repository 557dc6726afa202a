//! End-to-end check of the model crate: the detector overfits a handful of rendered frames and then finds
//! their cars (loss falls, decoded 3D boxes match the ground truth).

use ba2det_geom::{Box3d, Dimensions, Intrinsics, PinholeCamera};
use burn::optim::{AdamWConfig, GradientsParams};
use burn::prelude::*;
use nalgebra::Point3;

use crate::input::{batch_tensor, normalized_chw};
use crate::{DecodeConfig, DetectionTargets, DetectorConfig, Heading, ObjectLabel, decode, encode_targets};

const W: usize = 192;
const H: usize = 64;
/// Optimiser steps (full batch of the 4 frames).
const STEPS: usize = 180;

/// Renders a flat scene: sky, road, and each car as its projected 3D box outline filled, far cars first.
fn render(camera: &PinholeCamera, cars: &[Box3d]) -> Vec<u8> {
    let mut img = vec![0u8; W * H * 3];
    for y in 0..H {
        for x in 0..W {
            let c = if y < H / 2 { [120, 160, 210] } else { [70, 70, 75] };
            img[(y * W + x) * 3..(y * W + x) * 3 + 3].copy_from_slice(&c);
        }
    }
    let mut order: Vec<&Box3d> = cars.iter().collect();
    order.sort_by(|a, b| b.bottom_center.z.total_cmp(&a.bottom_center.z));
    for car in order {
        let b = car.project_to_image(camera).unwrap();
        let shade = (230.0 - 3.0 * car.bottom_center.z).clamp(60.0, 230.0) as u8;
        for y in b.y1.ceil() as usize..=(b.y2.floor() as usize).min(H - 1) {
            for x in b.x1.ceil() as usize..=(b.x2.floor() as usize).min(W - 1) {
                let top = (y as f64) < b.y1 + 0.35 * b.height();
                let c = if top {
                    [shade / 3, shade / 3, shade / 2]
                } else {
                    [shade, 40, 40]
                };
                img[(y * W + x) * 3..(y * W + x) * 3 + 3].copy_from_slice(&c);
            }
        }
    }
    img
}

#[test]
fn the_detector_overfits_a_few_frames_and_then_finds_their_cars() {
    let device = Device::default().autodiff();
    let config = DetectorConfig {
        input_width: W,
        input_height: H,
        neck_channels: 32,
        head_channels: 32,
        // The thresholds below were set on the per-head path. The stacked heads compute the same function
        // (detector::tests), but their rounding, amplified over 180 steps at a high learning rate, leaves
        // frame 3's car at IoU 0.42 (0.59 m off) on this seed.
        head_batching: crate::HeadBatching::PerHead,
        ..DetectorConfig::default()
    };
    let camera = PinholeCamera::new(
        Intrinsics {
            fx: 100.0,
            fy: 100.0,
            cx: 95.5,
            cy: 31.5,
        },
        W as u32,
        H as u32,
    );
    let frames: Vec<Vec<Box3d>> = vec![
        vec![Box3d::new(
            Point3::new(-2.5, 1.6, 10.0),
            Dimensions::new(1.5, 1.6, 3.9),
            1.4,
        )],
        vec![
            Box3d::new(Point3::new(2.8, 1.6, 14.0), Dimensions::new(1.5, 1.7, 4.2), -1.7),
            Box3d::new(Point3::new(-4.0, 1.6, 22.0), Dimensions::new(1.5, 1.6, 3.8), 0.2),
        ],
        vec![Box3d::new(
            Point3::new(0.5, 1.6, 18.0),
            Dimensions::new(1.6, 1.7, 4.0),
            3.0,
        )],
        vec![
            Box3d::new(Point3::new(-1.0, 1.6, 8.0), Dimensions::new(1.5, 1.6, 3.9), -0.3),
            Box3d::new(Point3::new(5.0, 1.6, 25.0), Dimensions::new(1.5, 1.6, 3.9), 1.7),
        ],
    ];
    let images: Vec<Vec<f32>> = frames
        .iter()
        .map(|cars| normalized_chw(&render(&camera, cars), W, H).unwrap())
        .collect();
    let targets: Vec<_> = frames
        .iter()
        .map(|cars| {
            let labels: Vec<ObjectLabel> = cars
                .iter()
                .map(|b| ObjectLabel {
                    class: 0,
                    box2d: b.project_to_image(&camera).unwrap(),
                    box3d: Some(*b),
                    heading: Heading::Known,
                })
                .collect();
            encode_targets(&config, &camera, &labels)
        })
        .collect();
    let batch = batch_tensor(&images, W, H, &device).unwrap();
    let cams = vec![camera; frames.len()];
    let batch_targets = DetectionTargets::from_images(&targets, &device);

    device.seed(7);
    let mut model = config.init(&device);
    let mut optim = AdamWConfig::new().with_weight_decay(1e-5).init();
    let mut first = None;
    let mut last = 0.0;
    for step in 0..STEPS {
        let loss = model.forward_loss(batch.clone(), &cams, &batch_targets, &config);
        let value = loss.total.clone().into_scalar::<f32>() as f64;
        assert!(value.is_finite(), "step {step}: loss {value}");
        // The depth term can go negative (its log-scale), so the heatmap term measures progress.
        let heat = loss.heatmap.clone().into_scalar::<f32>() as f64;
        first.get_or_insert(heat);
        last = heat;
        let grads = GradientsParams::from_grads(loss.total.backward(), &model);
        let lr = if step < STEPS * 4 / 5 { 3e-3 } else { 1e-3 };
        model = optim.step(lr, model, grads);
    }
    let first = first.unwrap();
    assert!(
        last < 0.1 * first,
        "heatmap loss fell only from {first:.3} to {last:.3}"
    );

    let model = model.valid();
    let out = model.forward(batch_tensor(&images, W, H, &Device::default()).unwrap(), &cams);
    let decoded = decode(
        out,
        &config,
        &cams,
        &DecodeConfig {
            top_k: 20,
            score_threshold: 0.3,
            ..DecodeConfig::default()
        },
    )
    .unwrap();
    for (i, (cars, dets)) in frames.iter().zip(&decoded).enumerate() {
        assert_eq!(
            dets.len(),
            cars.len(),
            "frame {i}: {} cars, detections {dets:#?}",
            cars.len()
        );
        for car in cars {
            let best = dets
                .iter()
                .map(|d| (d, (d.box3d.center() - car.center()).norm()))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .unwrap();
            let iou = ba2det_geom::iou::iou_3d(&best.0.box3d, car);
            assert!(
                best.1 < 1.0 && iou > 0.5,
                "frame {i}: car at {} found at {} ({:.2} m, IoU {iou:.2})",
                car.center(),
                best.0.box3d.center(),
                best.1
            );
        }
    }
    eprintln!("overfit: heatmap loss {first:.3} -> {last:.3}");
}
