//! FLOPs and bytes of a recording: the sum of what each op recorded (`gpu::Cost`), and the
//! U-Net step's ops sorted into the categories of VIDM-SPEC §8.2's FLOP table.

use crate::gpu::{Define, Op, Recording};
use serde::Serialize;

/// The categories of VIDM-SPEC §8.2's FLOP table, plus the ops it leaves out.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum OpKind {
    /// Per-frame 3x3 convs, the input conv included.
    Conv3x3,
    Skip1x1,
    /// Attention qkv and proj_out.
    AttnProj,
    AttnScores,
    AttnValues,
    TimeJoin,
    FinalConv,
    Linear,
    GroupNorm,
    /// Concat, resampling, input assembly, the DDIM update.
    Elementwise,
}

#[derive(Clone, Copy, Debug)]
pub struct OpCost {
    pub kind: OpKind,
    /// Latent side length the op runs at (0 for the linears and norms).
    pub side: usize,
    pub flops: f64,
    pub bytes: f64,
}

/// (FLOPs, bytes) of the whole recording.
pub fn total(recording: &Recording) -> (f64, f64) {
    recording.ops.iter().fold((0.0, 0.0), |(f, b), op| (f + op.cost.flops, b + op.cost.bytes()))
}

/// The kernel size of a conv op.
fn ksize(op: &Op) -> u32 {
    op.kernel
        .defines
        .iter()
        .find_map(|(n, d)| match (n, d) {
            (&"KSIZE", Define::U32(k)) => Some(*k),
            _ => None,
        })
        .expect("a conv kernel has KSIZE")
}

/// A define of an op's kernel.
fn define(op: &Op, name: &str) -> Option<u32> {
    op.kernel.defines.iter().find_map(|(n, d)| match d {
        Define::U32(v) if *n == name => Some(*v),
        _ => None,
    })
}

/// The layer kind of a segmenter op (the `vidm bench --segmenter` breakdown): convs by kernel size,
/// stride, dilation (ASPP's rates apart) and grouping; the rest by kernel entry.
pub fn layer_kind(op: &Op) -> String {
    if op.kernel.family != "conv" {
        return op.kernel.entry.to_string();
    }
    let (k, stride, dilation) = (ksize(op), define(op, "STRIDE").unwrap_or(1), define(op, "DILATION").unwrap_or(1));
    let mut kind = if op.kernel.entry == "conv2d_depthwise" { format!("depthwise{k}x{k}") } else { format!("conv{k}x{k}") };
    if stride > 1 {
        kind += &format!("/{stride}");
    }
    if dilation >= 12 {
        kind += " dilated (ASPP)";
    } else if dilation > 1 {
        kind += " dilated";
    }
    kind
}

/// The §8.2 category of a U-Net conv, by the module it is (the labels are the reference's names).
fn conv_kind(op: &Op) -> OpKind {
    match op.label.as_str() {
        "out.2" => OpKind::TimeJoin,
        "out.4" => OpKind::FinalConv,
        l if l.ends_with(".skip_connection") => OpKind::Skip1x1,
        _ if ksize(op) == 3 => OpKind::Conv3x3,
        // The other 1x1s are the attention blocks' qkv and proj_out.
        _ => OpKind::AttnProj,
    }
}

/// The ops of a recorded DDIM step (`frames` per row) by category and latent side; attention counts
/// its scores and its weighted values as halves of its FLOPs and bytes.
pub fn step_costs(step: &Recording, frames: usize) -> Vec<OpCost> {
    let side = |pixels: usize| (pixels as f64).sqrt().round() as usize;
    step.ops
        .iter()
        .flat_map(|op| {
            let c = op.cost;
            let whole = |kind, side| vec![OpCost { kind, side, flops: c.flops, bytes: c.bytes() }];
            // Attention and its 1x1s run on rows of T * side² tokens.
            let token_side = side(c.pixels / frames);
            match op.kernel.family {
                "attention" => {
                    let half = OpCost { kind: OpKind::AttnScores, side: token_side, flops: c.flops / 2.0, bytes: c.bytes() / 2.0 };
                    vec![half, OpCost { kind: OpKind::AttnValues, ..half }]
                }
                "conv" => match conv_kind(op) {
                    OpKind::AttnProj => whole(OpKind::AttnProj, token_side),
                    kind => whole(kind, side(c.pixels)),
                },
                "linear" => whole(OpKind::Linear, 0),
                "group_norm" => whole(OpKind::GroupNorm, 0),
                _ => whole(OpKind::Elementwise, side(c.pixels)),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::ModelConfig;
    use crate::ops::testing::gpu;
    use crate::pipeline::plan::PartPlans;
    use crate::pipeline::Precision;

    fn gflop(costs: &[OpCost], keep: impl Fn(&OpCost) -> bool) -> f64 {
        costs.iter().filter(|c| keep(c)).map(|c| c.flops).sum::<f64>() / 1e9
    }

    fn close(got: f64, want: f64, what: &str) {
        // The spec rounds to 2 decimals.
        assert!((got - want).abs() <= 0.006, "{what}: {got:.4} GFLOP, spec {want}");
    }

    /// The counts of the recorded full-size step (placeholder weights) against VIDM-SPEC §8.2.
    #[test]
    fn flop_counter_reproduces_spec_8_2() {
        let cfg = ModelConfig::default_full();
        let plans = PartPlans::record(&gpu(), &cfg, 1, Precision::F32).unwrap();
        let costs = step_costs(&plans.step, cfg.unet.frames);
        close(gflop(&costs, |_| true), 1347.43, "total");
        let kinds = [
            (OpKind::Conv3x3, 1035.15),
            (OpKind::Skip1x1, 40.53),
            (OpKind::AttnProj, 79.99),
            (OpKind::AttnScores, 94.76),
            (OpKind::AttnValues, 94.76),
            (OpKind::TimeJoin, 2.15),
            (OpKind::FinalConv, 0.06),
            (OpKind::Linear, 0.04),
        ];
        for (kind, want) in kinds {
            close(gflop(&costs, |c| c.kind == kind), want, &format!("{kind:?}"));
        }
        for (side, conv3, skip, proj, scores) in [
            (64, 425.73, 15.03, 0.0, 0.0),
            (32, 338.23, 13.96, 42.95, 85.90),
            (16, 186.03, 8.05, 24.16, 8.05),
            (8, 85.16, 3.49, 12.88, 0.81),
        ] {
            let at = |kind: OpKind| gflop(&costs, |c| c.kind == kind && c.side == side);
            close(at(OpKind::Conv3x3), conv3, &format!("3x3 at {side}"));
            close(at(OpKind::Skip1x1), skip, &format!("skip at {side}"));
            close(at(OpKind::AttnProj), proj, &format!("qkv+proj at {side}"));
            close(at(OpKind::AttnScores), scores, &format!("QK at {side}"));
        }
        // Weight traffic alone is the U-Net's 1.55 GB of parameters; activations come on top.
        let gb = costs.iter().map(|c| c.bytes).sum::<f64>() / 1e9;
        assert!(gb > 1.55 && gb < 20.0, "{gb} GB");
        assert_eq!(total(&plans.step).0, costs.iter().map(|c| c.flops).sum::<f64>());
    }
}
