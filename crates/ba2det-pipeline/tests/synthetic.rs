//! Reconstruction of a synthetic sequence (`ba2det_data::synth`, 30 frames at 1242 × 375) scored against its
//! ground-truth poses: the synthetic quality bars for reprojection error and trajectory error.

use ba2det_data::synth::{SynthConfig, render_and_open};
use ba2det_geom::sfm::{PoseMode, SfmConfig};
use ba2det_pipeline::reconstruct::{open_sequences, reconstruct_sequence};

#[test]
fn a_synthetic_drive_is_recovered_within_the_synthetic_bars() {
    let data = tempfile::tempdir().unwrap();
    render_and_open(data.path(), SynthConfig::default().seed, 1, 30, 1.0).unwrap();
    let inputs = open_sequences(data.path(), None).unwrap();
    assert_eq!(inputs.len(), 1);
    for mode in [PoseMode::Estimate, PoseMode::Given] {
        let out = tempfile::tempdir().unwrap();
        let sfm = SfmConfig {
            pose_mode: mode,
            ..SfmConfig::default()
        };
        let report = reconstruct_sequence(&inputs[0], &sfm, out.path(), &|_, _| {}).unwrap();
        let stats = report
            .stats
            .as_ref()
            .unwrap_or_else(|| panic!("{mode:?} skipped: {:?}", report.skipped));
        println!("{mode:?}: {stats:?}");
        assert_eq!(stats.registered, 30, "{mode:?}");
        assert!(
            stats.reprojection_rmse_px <= 1.0,
            "{mode:?}: RMSE {} px (bar 1 px)",
            stats.reprojection_rmse_px
        );
        assert!(
            stats.dynamic_points > 0,
            "{mode:?}: no point flagged dynamic although cars move"
        );
        if mode == PoseMode::Estimate {
            let t = report.trajectory.unwrap();
            println!(
                "ATE {:.4} m = {:.4} % of {:.1} m, scale error {:.2} %",
                t.ate_sim3_m, t.ate_sim3_percent, t.path_length_m, t.scale_error_percent
            );
            assert!(
                t.ate_sim3_percent <= 0.5,
                "ATE {} % of the path (bar 0.5 %)",
                t.ate_sim3_percent
            );
            assert!(
                t.scale_error_percent <= 5.0,
                "scale error {} % (bar 5 %)",
                t.scale_error_percent
            );
        }
    }
}
