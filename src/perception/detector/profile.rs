//! Where the network's time goes: each node of the optimized plan timed in one run
//! ([`Detector::infer_profiled`]), and over several runs the median time per kind of
//! operation ([`by_op`]) and per node ([`slowest`]). `avoharvest perceive --profile` prints
//! them, to set beside onnxruntime's profile of the same model (issue 14).

use std::collections::BTreeMap;
use std::time::Instant;

use tract_onnx::tract_core::plan::eval;

use super::{Detector, DetectorError, Input, RawOutput};
use crate::perception::pipeline::median;

/// One node of the plan in one run.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeTime {
    /// Its id in the optimized plan.
    pub node: usize,
    /// Its name (the ONNX node's, or the optimizer's for a node it made).
    pub name: String,
    /// Its kind of operation, as tract names it (`Conv`, `OptMatMul`, `Sigmoid`, ...).
    pub op: String,
    /// Its output's shape.
    pub shape: Vec<usize>,
    /// Wall time (ms).
    pub ms: f64,
}

/// One kind of operation over several runs.
#[derive(Debug, Clone, PartialEq)]
pub struct OpTime {
    /// The kind, as in [`NodeTime::op`].
    pub op: String,
    /// Nodes of that kind in the plan.
    pub nodes: usize,
    /// Median over the runs of the kind's summed time in a run (ms).
    pub ms: f64,
}

impl Detector {
    /// Runs the network as [`Detector::infer`] does, and times each node on the way: the
    /// outputs, then every node that ran, in the plan's order. The clock reads between nodes
    /// cost well under a microsecond each, against a network of a few hundred nodes.
    pub fn infer_profiled(
        &self,
        input: Input,
    ) -> Result<(RawOutput, Vec<NodeTime>), DetectorError> {
        let mut times = Vec::new();
        let raw = self.run_network(input, |plan, inputs| {
            let mut state = plan.spawn()?;
            state.run_plan_with_eval(inputs, |ctx, st, node, inputs| {
                let t0 = Instant::now();
                let out = eval(ctx, st, node, inputs);
                times.push(NodeTime {
                    node: node.id,
                    name: node.name.clone(),
                    op: node.op().name().to_string(),
                    shape: out
                        .as_ref()
                        .ok()
                        .and_then(|o| o.first())
                        .map(|t| t.shape().to_vec())
                        .unwrap_or_default(),
                    ms: t0.elapsed().as_secs_f64() * 1e3,
                });
                out
            })
        })?;
        Ok((raw, times))
    }

    /// What tract says of node `node` of the plan (for a matrix product its `m`, `k`, `n`
    /// and the kernel it picked), empty for an id it does not have.
    pub fn node_info(&self, node: usize) -> Vec<String> {
        self.plan
            .model()
            .nodes
            .get(node)
            .and_then(|n| n.op().info().ok())
            .unwrap_or_default()
    }
}

/// Per kind of operation over `runs` (each a [`Detector::infer_profiled`] list): the nodes
/// of that kind and the median of its summed time per run, slowest kind first.
pub fn by_op(runs: &[Vec<NodeTime>]) -> Vec<OpTime> {
    let mut kinds: BTreeMap<&str, (usize, Vec<f64>)> = BTreeMap::new();
    for (r, run) in runs.iter().enumerate() {
        let mut nodes: BTreeMap<&str, usize> = BTreeMap::new();
        for n in run {
            let k = kinds
                .entry(&n.op)
                .or_insert_with(|| (0, vec![0.0; runs.len()]));
            k.1[r] += n.ms;
            *nodes.entry(&n.op).or_default() += 1;
        }
        for (op, count) in nodes {
            let k = kinds.get_mut(op).expect("entered above");
            k.0 = k.0.max(count);
        }
    }
    let mut out: Vec<OpTime> = kinds
        .into_iter()
        .map(|(op, (nodes, mut ms))| OpTime {
            op: op.to_string(),
            nodes,
            ms: median(&mut ms).unwrap_or(0.0),
        })
        .collect();
    out.sort_by(|a, b| b.ms.total_cmp(&a.ms).then_with(|| a.op.cmp(&b.op)));
    out
}

/// The `n` nodes with the largest median time over `runs`, slowest first; each carries
/// that median as its time.
pub fn slowest(runs: &[Vec<NodeTime>], n: usize) -> Vec<NodeTime> {
    let mut nodes: BTreeMap<usize, (NodeTime, Vec<f64>)> = BTreeMap::new();
    for run in runs {
        for t in run {
            nodes
                .entry(t.node)
                .or_insert_with(|| (t.clone(), Vec::new()))
                .1
                .push(t.ms);
        }
    }
    let mut out: Vec<NodeTime> = nodes
        .into_values()
        .map(|(mut t, mut ms)| {
            t.ms = median(&mut ms).unwrap_or(0.0);
            t
        })
        .collect();
    out.sort_by(|a, b| b.ms.total_cmp(&a.ms).then_with(|| a.node.cmp(&b.node)));
    out.truncate(n);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(node: usize, op: &str, ms: f64) -> NodeTime {
        NodeTime {
            node,
            name: format!("n{node}"),
            op: op.to_string(),
            shape: vec![1, 16, 8, 10],
            ms,
        }
    }

    #[test]
    fn kinds_sum_their_nodes_per_run_then_take_the_median_over_runs() {
        let runs = vec![
            vec![t(0, "Conv", 2.0), t(1, "Sigmoid", 0.5), t(2, "Conv", 3.0)],
            vec![t(0, "Conv", 2.0), t(1, "Sigmoid", 0.7), t(2, "Conv", 9.0)],
            vec![t(0, "Conv", 1.0), t(1, "Sigmoid", 0.6), t(2, "Conv", 3.0)],
        ];
        // Conv per run: 5, 11, 4 -> 5; Sigmoid 0.5, 0.7, 0.6 -> 0.6.
        assert_eq!(
            by_op(&runs),
            vec![
                OpTime {
                    op: "Conv".into(),
                    nodes: 2,
                    ms: 5.0
                },
                OpTime {
                    op: "Sigmoid".into(),
                    nodes: 1,
                    ms: 0.6
                },
            ]
        );
        assert!(by_op(&[]).is_empty());
    }

    #[test]
    fn the_slowest_nodes_by_their_median_first() {
        let runs = vec![
            vec![t(0, "Conv", 2.0), t(1, "Sigmoid", 0.5), t(2, "Conv", 30.0)],
            vec![t(0, "Conv", 2.0), t(1, "Sigmoid", 0.7), t(2, "Conv", 1.0)],
            vec![t(0, "Conv", 4.0), t(1, "Sigmoid", 0.6), t(2, "Conv", 1.5)],
        ];
        let s = slowest(&runs, 2);
        assert_eq!(
            s.iter().map(|n| (n.node, n.ms)).collect::<Vec<_>>(),
            vec![(0, 2.0), (2, 1.5)],
            "one slow run does not make a slow node"
        );
        assert_eq!(s[0].name, "n0");
        assert_eq!(slowest(&runs, 10).len(), 3);
    }
}
