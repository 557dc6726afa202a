//! Network input: how an RGB image becomes the normalised `[3, H, W]` tensor data the detector expects.

use burn::prelude::*;

use crate::ModelError;

/// Per-channel mean (RGB, 0–1 scale) subtracted from the input (ImageNet's).
pub const IMAGE_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
/// Per-channel standard deviation (RGB, 0–1 scale) the input is divided by (ImageNet's).
pub const IMAGE_STD: [f32; 3] = [0.229, 0.224, 0.225];

/// Normalised channel-major values of an interleaved RGB8 image already at the network input size.
///
/// # Errors
/// [`ModelError::Shape`] when `rgb` is not `width · height · 3` bytes.
pub fn normalized_chw(rgb: &[u8], width: usize, height: usize) -> Result<Vec<f32>, ModelError> {
    if rgb.len() != width * height * 3 {
        return Err(ModelError::Shape {
            what: "RGB8 image bytes",
            expected: format!("{width}x{height}x3 = {}", width * height * 3),
            got: rgb.len().to_string(),
        });
    }
    let plane = width * height;
    let mut out = vec![0.0f32; 3 * plane];
    for (i, px) in rgb.chunks_exact(3).enumerate() {
        for c in 0..3 {
            out[c * plane + i] = (px[c] as f32 / 255.0 - IMAGE_MEAN[c]) / IMAGE_STD[c];
        }
    }
    Ok(out)
}

/// Stacks normalised images (each from [`normalized_chw`]) into a batch tensor.
///
/// # Shapes
/// - output `[images.len(), 3, height, width]`
///
/// # Errors
/// [`ModelError::Shape`] when an image has the wrong number of values.
pub fn batch_tensor(
    images: &[Vec<f32>],
    width: usize,
    height: usize,
    device: &Device,
) -> Result<Tensor<4>, ModelError> {
    let mut values = Vec::with_capacity(images.len() * 3 * width * height);
    for img in images {
        if img.len() != 3 * width * height {
            return Err(ModelError::Shape {
                what: "normalised image values",
                expected: (3 * width * height).to_string(),
                got: img.len().to_string(),
            });
        }
        values.extend_from_slice(img);
    }
    Ok(Tensor::from_data(
        TensorData::new(values, [images.len(), 3, height, width]),
        device,
    ))
}
