//! The training objective: the report's losses of [`crate::train::loss`] on the dataset's
//! cost fields, and their parts as named log columns.

use anyhow::Result;
use burn::tensor::Tensor;

use crate::train::env::{CostField, Sample};
use crate::train::loss::{batch_loss, LossConfig, LossParts};
use crate::train::trainer::Objective;

/// The real objective: the report's losses of `train::loss` on the dataset's fields.
pub struct CostObjective<'a> {
    /// Signed distance and goal cost-to-go.
    pub field: &'a dyn CostField,
    /// Loss weights and the decode configuration.
    pub cfg: LossConfig,
}

impl Objective for CostObjective<'_> {
    fn loss(
        &self,
        head: Tensor<4>,
        batch: &[&Sample],
        indices: &[usize],
    ) -> Result<(Tensor<1>, Vec<(String, f32)>)> {
        let (l, p) = batch_loss(head, batch, indices, self.field, &self.cfg);
        Ok((l, loss_parts(&p)))
    }
}

/// The loss parts as (name, value) columns of the log.
pub fn loss_parts(p: &LossParts) -> Vec<(String, f32)> {
    [
        ("generation", p.generation),
        ("rank", p.rank),
        ("inner_reg", p.inner_reg),
        ("radius", p.radius),
        ("cost", p.cost),
        ("safety", p.safety),
        ("jerk", p.jerk),
        ("acc", p.acc),
        ("time", p.time),
        ("goal", p.goal),
        ("feasible", p.feasible),
        ("collision_rate", p.collision_rate),
        ("all_collide_rate", p.all_collide_rate),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect()
}
