//! The network: a PointNet-style set encoder over the points, an MLP over the context, and a fused head.

use burn::nn::{Initializer, Linear, LinearConfig, Relu};
use burn::prelude::*;

use super::GbaLearnerConfig;

/// Outputs of the head: centre (3), log-size (3), doubled angle (2), confidence logit (1).
pub const GBA_OUTPUTS: usize = 9;

impl GbaLearnerConfig {
    /// Builds the network with fresh weights on `device`.
    ///
    /// # Panics
    /// If the configuration breaks a contract [`GbaLearnerConfig::validate`] checks; call it first on user input.
    pub fn init(&self, device: &Device) -> GbaLearner {
        if let Err(e) = self.validate() {
            panic!("GbaLearnerConfig::init: {e}");
        }
        let mut point_layers = Vec::with_capacity(self.point_channels.len());
        let mut width = self.point_features;
        for &c in &self.point_channels {
            point_layers.push(LinearConfig::new(width, c).init(device));
            width = c;
        }
        let pooled = width;
        let fused = pooled + self.context_channels;
        GbaLearner {
            point_layers,
            context_in: LinearConfig::new(self.context_features, self.context_channels).init(device),
            context_out: LinearConfig::new(self.context_channels, self.context_channels).init(device),
            head_in: LinearConfig::new(fused, self.head_channels).init(device),
            head_mid: LinearConfig::new(self.head_channels, self.head_channels).init(device),
            output: LinearConfig::new(self.head_channels, GBA_OUTPUTS)
                .with_initializer(Initializer::Normal { mean: 0.0, std: 0.01 })
                .init(device),
            activation: Relu::new(),
        }
    }
}

/// The GBA-Learner G_θ (see the module docs of [`super`]).
#[derive(Module, Debug)]
pub struct GbaLearner {
    point_layers: Vec<Linear>,
    context_in: Linear,
    context_out: Linear,
    head_in: Linear,
    head_mid: Linear,
    output: Linear,
    activation: Relu,
}

/// What [`GbaLearner::forward`] predicts, in the object's reference frame.
#[derive(Debug, Clone)]
pub struct GbaOutput {
    /// `[batch, 3]` bottom centre (x, y, z), metres.
    pub centre: Tensor<2>,
    /// `[batch, 3]` ln(size / prior) for height, width, length.
    pub log_size: Tensor<2>,
    /// `[batch, 2]` unnormalised (cos 2θ, sin 2θ) of the yaw θ.
    pub angle: Tensor<2>,
    /// `[batch]` logit of "this box is right" (BEV IoU ≥ 0.5 with the truth).
    pub confidence: Tensor<1>,
}

impl GbaLearner {
    /// Runs the network.
    ///
    /// # Shapes
    /// - `points`: `[batch, max_points, point_features]`
    /// - `mask`: `[batch, max_points]`, 1 for real points, 0 for padding
    /// - `context`: `[batch, context_features]`
    /// - outputs: see [`GbaOutput`]
    pub fn forward(&self, points: Tensor<3>, mask: Tensor<2>, context: Tensor<2>) -> GbaOutput {
        let mut x = points;
        for layer in &self.point_layers {
            x = self.activation.forward(layer.forward(x)); // [batch, max_points, c]
        }
        // ReLU features are ≥ 0, so zeroing the padded points leaves the max over real points unchanged.
        let x = x * mask.unsqueeze_dim::<3>(2); // [batch, max_points, c]
        let pooled = x.max_dim(1).squeeze_dim::<2>(1); // [batch, c]
        let c = self.activation.forward(self.context_in.forward(context)); // [batch, context_channels]
        let c = self.activation.forward(self.context_out.forward(c)); // [batch, context_channels]
        let h = Tensor::cat(vec![pooled, c], 1); // [batch, c + context_channels]
        let h = self.activation.forward(self.head_in.forward(h)); // [batch, head_channels]
        let h = self.activation.forward(self.head_mid.forward(h)); // [batch, head_channels]
        let out = self.output.forward(h); // [batch, 9]
        GbaOutput {
            centre: out.clone().narrow(1, 0, 3),
            log_size: out.clone().narrow(1, 3, 3),
            angle: out.clone().narrow(1, 6, 2),
            confidence: out.narrow(1, 8, 1).squeeze_dim::<1>(1),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn forward_gives_the_documented_shapes() {
        let device = Device::default();
        let config = GbaLearnerConfig {
            max_points: 16,
            ..GbaLearnerConfig::default()
        };
        let model = config.init(&device);
        let points = Tensor::<3>::random(
            [5, 16, config.point_features],
            burn::tensor::Distribution::Normal(0.0, 1.0),
            &device,
        );
        let mask = Tensor::<2>::ones([5, 16], &device);
        let context = Tensor::<2>::zeros([5, config.context_features], &device);
        let out = model.forward(points, mask, context);
        assert_eq!(out.centre.dims(), [5, 3]);
        assert_eq!(out.log_size.dims(), [5, 3]);
        assert_eq!(out.angle.dims(), [5, 2]);
        assert_eq!(out.confidence.dims(), [5]);
    }

    #[test]
    fn padded_points_do_not_change_the_output() {
        let device = Device::default();
        let config = GbaLearnerConfig {
            max_points: 8,
            ..GbaLearnerConfig::default()
        };
        let model = config.init(&device);
        let real = Tensor::<3>::random(
            [1, 4, config.point_features],
            burn::tensor::Distribution::Normal(0.0, 1.0),
            &device,
        );
        let pad_a = Tensor::<3>::zeros([1, 4, config.point_features], &device);
        let pad_b = Tensor::<3>::random(
            [1, 4, config.point_features],
            burn::tensor::Distribution::Normal(5.0, 3.0),
            &device,
        );
        let mask = Tensor::<2>::cat(
            vec![Tensor::ones([1, 4], &device), Tensor::zeros([1, 4], &device)],
            1,
        );
        let context = Tensor::<2>::ones([1, config.context_features], &device);
        let run = |pad: Tensor<3>| {
            let points = Tensor::cat(vec![real.clone(), pad], 1);
            model
                .forward(points, mask.clone(), context.clone())
                .centre
                .into_data()
                .try_into_vec_as::<f32>()
                .unwrap()
        };
        let (a, b) = (run(pad_a), run(pad_b));
        let diff = a
            .iter()
            .zip(&b)
            .map(|(p, q)| (p - q).abs())
            .fold(0.0f32, f32::max);
        assert!(
            diff < 1e-6,
            "padding changed the centre by {diff}: {a:?} vs {b:?}"
        );
    }

    #[test]
    #[should_panic = "GbaLearnerConfig::init: invalid detector config gba point_channels: []"]
    fn a_config_without_point_layers_is_refused() {
        let config = GbaLearnerConfig {
            point_channels: vec![],
            ..GbaLearnerConfig::default()
        };
        let _ = config.init(&Device::default());
    }
}
