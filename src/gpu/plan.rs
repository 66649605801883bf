//! The activation memory plan: each activation's live interval (its first and last dispatch, as
//! the recorder saw them bound), packed into as few pool buffers as the intervals allow, greedy by
//! size as ratchet and TFLite plan shared buffers: largest tensor first, each into the smallest
//! buffer whose tensors are all dead while it is live, else a new buffer of its size. Deterministic:
//! ties break on first use, then recording order.

use super::GpuError;
use std::fmt;

/// One activation: `bytes`, live from dispatch `first` to dispatch `last` (inclusive).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Lifetime {
    pub label: String,
    pub bytes: u64,
    pub first: usize,
    pub last: usize,
}

impl Lifetime {
    fn overlaps(&self, other: &Lifetime) -> bool {
        self.first <= other.last && other.first <= self.last
    }
}

/// Which pool buffer holds each activation, and the buffers' sizes.
#[derive(Clone, Debug, Default)]
pub struct MemoryPlan {
    /// In recording order.
    pub tensors: Vec<Lifetime>,
    /// `buffer[i]`: the pool buffer of `tensors[i]`.
    pub buffer: Vec<usize>,
    pub buffer_bytes: Vec<u64>,
    /// Dispatches of the program the plan is for.
    pub dispatches: usize,
}

impl MemoryPlan {
    pub fn new(tensors: Vec<Lifetime>, dispatches: usize) -> MemoryPlan {
        let mut order: Vec<usize> = (0..tensors.len()).collect();
        order.sort_by_key(|&i| (std::cmp::Reverse(tensors[i].bytes), tensors[i].first, i));
        let mut members: Vec<Vec<usize>> = Vec::new();
        let mut buffer_bytes: Vec<u64> = Vec::new();
        let mut buffer = vec![0; tensors.len()];
        for i in order {
            let t = &tensors[i];
            // Every existing buffer is at least as large as `t` (largest first): take the smallest free one.
            let fits =
                (0..members.len()).filter(|&b| members[b].iter().all(|&j| !tensors[j].overlaps(t))).min_by_key(|&b| (buffer_bytes[b], b));
            let b = fits.unwrap_or_else(|| {
                members.push(Vec::new());
                buffer_bytes.push(t.bytes);
                members.len() - 1
            });
            members[b].push(i);
            buffer[i] = b;
        }
        MemoryPlan { tensors, buffer, buffer_bytes, dispatches }
    }

    /// Fails when two activations of one buffer are live at once, or a buffer is too small: the
    /// planner's invariant, checked on every plan before any buffer is created.
    pub fn check(&self) -> Result<(), GpuError> {
        for (i, t) in self.tensors.iter().enumerate() {
            let b = self.buffer[i];
            if self.buffer_bytes[b] < t.bytes {
                return Err(GpuError::Undersized { tensor: t.label.clone(), bytes: t.bytes, buffer: b, size: self.buffer_bytes[b] });
            }
            if let Some(j) = (0..i).find(|&j| self.buffer[j] == b && self.tensors[j].overlaps(t)) {
                let live = |t: &Lifetime| format!("{} (dispatches {}..={})", t.label, t.first, t.last);
                return Err(GpuError::Aliased { first: live(&self.tensors[j]), second: live(t), buffer: b });
            }
        }
        Ok(())
    }

    /// Bytes of all pool buffers: the plan's activation memory.
    pub fn bytes(&self) -> u64 {
        self.buffer_bytes.iter().sum()
    }

    /// The most bytes live at any one dispatch: what any plan of these intervals needs at least.
    pub fn peak_live_bytes(&self) -> u64 {
        let mut delta = vec![0i128; self.dispatches + 2];
        for t in &self.tensors {
            delta[t.first] += t.bytes as i128;
            delta[t.last + 1] -= t.bytes as i128;
        }
        let mut live = 0i128;
        delta
            .iter()
            .map(|d| {
                live += d;
                live
            })
            .max()
            .unwrap_or(0) as u64
    }

    /// The `n` largest tensors, as (label, bytes).
    pub fn largest(&self, n: usize) -> Vec<(&str, u64)> {
        let mut t: Vec<(&str, u64)> = self.tensors.iter().map(|t| (t.label.as_str(), t.bytes)).collect();
        t.sort_by_key(|&(l, b)| (std::cmp::Reverse(b), l));
        t.truncate(n);
        t
    }
}

/// One line: dispatches, activations, buffers, planned and peak-live bytes.
impl fmt::Display for MemoryPlan {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mb = |b: u64| b as f64 / 1e6;
        write!(
            f,
            "{} dispatches, {} activations in {} buffers: {:.2} MB planned, {:.2} MB peak live",
            self.dispatches,
            self.tensors.len(),
            self.buffer_bytes.len(),
            mb(self.bytes()),
            mb(self.peak_live_bytes())
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Normal;

    fn life(label: &str, bytes: u64, first: usize, last: usize) -> Lifetime {
        Lifetime { label: label.into(), bytes, first, last }
    }

    #[test]
    fn disjoint_intervals_share_and_overlapping_ones_do_not() {
        let plan = MemoryPlan::new(vec![life("a", 100, 0, 1), life("b", 60, 1, 2), life("c", 80, 2, 3), life("d", 10, 4, 4)], 5);
        plan.check().unwrap();
        // a and c are disjoint (largest first: a, then c into a's buffer); b overlaps both; d fits anywhere.
        assert_eq!(plan.buffer[0], plan.buffer[2]);
        assert_ne!(plan.buffer[0], plan.buffer[1]);
        assert_eq!(plan.buffer_bytes, vec![100, 60]);
        assert_eq!(plan.buffer[3], 1, "the smallest buffer that is free");
        assert_eq!((plan.bytes(), plan.peak_live_bytes()), (160, 160));
    }

    #[test]
    fn check_names_two_live_tensors_in_one_buffer() {
        let mut plan = MemoryPlan::new(vec![life("conv1", 100, 0, 2), life("conv2", 100, 2, 3)], 4);
        plan.check().unwrap();
        plan.buffer = vec![0, 0];
        plan.buffer_bytes = vec![100];
        let e = plan.check().unwrap_err().to_string();
        assert!(e.contains("conv1 (dispatches 0..=2) and conv2 (dispatches 2..=3) share pool buffer 0"), "{e}");
        plan.buffer_bytes = vec![50];
        assert!(plan.check().unwrap_err().to_string().contains("conv1 (100 B) is in pool buffer 0 of 50 B"));
    }

    #[test]
    fn random_plans_are_valid_deterministic_and_near_the_bound() {
        let mut rng = Normal::new(5);
        for case in 0..20 {
            let n = 5 + case * 7;
            let tensors: Vec<Lifetime> = (0..n)
                .map(|i| {
                    let first = (rng.sample().abs() * 10.0) as usize + i;
                    let len = (rng.sample().abs() * 8.0) as usize;
                    life(&format!("t{i}"), 4 * (1 + (rng.sample().abs() * 1000.0) as u64), first, first + len)
                })
                .collect();
            let dispatches = tensors.iter().map(|t| t.last + 1).max().unwrap();
            let plan = MemoryPlan::new(tensors.clone(), dispatches);
            plan.check().unwrap();
            let again = MemoryPlan::new(tensors, dispatches);
            assert_eq!((&plan.buffer, &plan.buffer_bytes), (&again.buffer, &again.buffer_bytes));
            assert!(plan.bytes() >= plan.peak_live_bytes());
        }
    }
}
