//! The GBA-Learner G_θ: from an object's partial evidence (its point cluster, its 2D boxes and viewing rays,
//! the box fitted to what was seen) to its complete 3D box.
//!
//! ```text
//! points [B,N,Fp] ─ shared MLP ─ masked max-pool ─┐
//!                                                 ├ concat ─ MLP ─┬ centre     [B,3]  metres, reference frame
//! context [B,Fc] ─ MLP ───────────────────────────┘               ├ log-size   [B,3]  ln(hwl / class prior)
//!                                                                 ├ angle      [B,2]  (cos 2θ, sin 2θ)
//!                                                                 └ confidence [B]    logit
//! ```
//! Everything is expressed in the object's **reference frame** (chosen by the caller, see
//! `ba2det-train`'s gba stage): a y-down frame on the ground under the object whose z axis points away from
//! the cameras that saw it. The yaw is predicted modulo π through the doubled angle, because static clusters
//! cannot tell front from back.
//!
//! Split into the settings ([`config`]), the network ([`model`]), host-side evidence, targets and decoding
//! ([`batch`]), the loss ([`loss`]) and checkpoints ([`checkpoint`]).

pub mod batch;
pub mod checkpoint;
pub mod config;
pub mod loss;
pub mod model;

pub use batch::{GbaBatch, GbaEvidence, GbaPrediction, GbaTarget};
pub use checkpoint::{load_gba_checkpoint, save_gba_checkpoint};
pub use config::GbaLearnerConfig;
pub use loss::{GBA_LOSS_NAMES, GbaLoss, GbaTargets};
pub use model::{GbaLearner, GbaOutput};
