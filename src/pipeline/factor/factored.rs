//! One frame's factorization: I_env, I_agent, M_agent, the agent's point and its abstraction.

use super::draw::AgentLayer;
use crate::pipeline::image::{Mask, Point, Rgb8};

/// One frame's factorization.
#[derive(Clone, Debug)]
pub struct Factored {
    /// The sample's frame indices in the clip or stream: context oldest first, then this frame.
    pub order: Vec<usize>,
    /// The frame as the inpainter saw it: cropped and resized, or whole in full-frame mode.
    pub raw: Rgb8,
    /// I_env: `raw` with the agent inpainted away; `raw` itself outside `mask`.
    pub env: Rgb8,
    /// I_agent.
    pub agent: AgentLayer,
    /// M_agent: the dilated binary mask that was inpainted.
    pub mask: Mask,
    /// The agent's top-most point ([`Mask::top_point`]); None when the mask is empty.
    pub point: Option<Point>,
    /// The agent-agnostic abstraction: `env` with a dot at `point`.
    pub abstraction: Rgb8,
}

impl Factored {
    /// This frame's index (the last of `order`).
    pub fn target(&self) -> usize {
        *self.order.last().expect("an order ends with its target")
    }

    /// A line for the user when the mask is empty or covers the whole frame.
    pub fn notice(&self) -> Option<&'static str> {
        if self.point.is_none() {
            Some("the mask is empty: nothing to inpaint, env is the frame unchanged")
        } else if self.mask.is_full() {
            Some("warning: the mask covers the whole frame, so env shows nothing of this frame (all of it is inpainted)")
        } else {
            None
        }
    }
}
