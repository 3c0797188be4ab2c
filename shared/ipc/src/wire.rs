//! Every conversion between the wire types and the core's: the one place that knows how a 5×5
//! block, a node's parameters, a plan and a planning problem are laid out in a message.

use crate::{Estimate, Problem, WirePlan, MAX_HORIZON, MAX_SENSORS};
use fimrh_core::config::Config;
use fimrh_core::fisher::Block;
use fimrh_core::model::NodeParams;
use fimrh_core::nalgebra::{Vector3, Vector5};
use fimrh_core::plan::{Best, PlanProblem};
use fimrh_core::settings;

/// A 5×5 block as 25 numbers, row by row.
pub fn block_to_row_major(b: &Block) -> [f64; 25] {
    std::array::from_fn(|i| b[(i / 5, i % 5)])
}

/// Inverse of [`block_to_row_major`].
pub fn block_from_row_major(v: &[f64; 25]) -> Block {
    Block::from_fn(|a, b| v[5 * a + b])
}

/// θ as the five numbers [γ, K, s_x, s_y, s_z].
pub fn params_to_wire(p: &NodeParams) -> [f64; 5] {
    let v = p.to_vector();
    std::array::from_fn(|i| v[i])
}

/// Inverse of [`params_to_wire`].
pub fn params_from_wire(p: &[f64; 5]) -> NodeParams {
    NodeParams::from_vector(&Vector5::from_column_slice(p))
}

/// The estimates and information blocks of the first `n` sensors of a wire message.
pub fn nodes_from_wire(
    params: &[[f64; 5]],
    information: &[[f64; 25]],
    n: usize,
) -> (Vec<NodeParams>, Vec<Block>) {
    let n = n.min(params.len()).min(information.len());
    let params = params[..n].iter().map(params_from_wire).collect();
    let info = information[..n].iter().map(block_from_row_major).collect();
    (params, info)
}

/// Write sensor `j`'s estimate, noise variance and information into an estimate message.
pub fn fill_node(msg: &mut Estimate, j: usize, p: &NodeParams, noise_var: f64, info: &Block) {
    msg.params[j] = params_to_wire(p);
    msg.noise_var[j] = noise_var;
    msg.information[j] = block_to_row_major(info);
}

impl WirePlan {
    /// From the planner's type.
    pub fn from_best(b: Option<Best>) -> Self {
        match b {
            Some(b) => WirePlan {
                cost: b.cost,
                moves: b.moves,
                len: b.len as u32,
            },
            None => WirePlan::NONE,
        }
    }

    /// To the planner's type.
    pub fn to_best(&self) -> Option<Best> {
        (self.len > 0 && self.len as usize <= MAX_HORIZON).then_some(Best {
            cost: self.cost,
            moves: self.moves,
            len: self.len as usize,
        })
    }
}

impl Problem {
    /// The wire form of planning problem `p` of agent `agent`, sequence number `seq`.
    pub fn of(seq: u64, agent: usize, p: &PlanProblem) -> Self {
        let mut m = Problem {
            seq,
            step: p.step as u64,
            agent: agent as u32,
            sensors: p.nodes.len() as u32,
            position: [p.position.x, p.position.y, p.position.z],
            params: [[0.0; 5]; MAX_SENSORS],
            noise_var: [0.0; MAX_SENSORS],
            information: [[0.0; 25]; MAX_SENSORS],
        };
        for (j, n) in p.nodes.iter().enumerate() {
            m.params[j] = params_to_wire(&n.params);
            m.noise_var[j] = n.noise_var;
            m.information[j] = block_to_row_major(&n.information);
        }
        m
    }

    /// The planning problem this message describes, under the run's config.
    pub fn plan_problem(&self, config: &Config) -> PlanProblem {
        let n = (self.sensors as usize).min(MAX_SENSORS);
        let (params, info) = nodes_from_wire(&self.params, &self.information, n);
        settings::plan_problem(
            config,
            config.planner.method,
            self.step as usize,
            Vector3::from(self.position),
            &params,
            &self.noise_var[..n],
            &info,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fimrh_core::plan::PlanNode;

    #[test]
    fn blocks_params_and_problems_round_trip_bit_for_bit() {
        let b = Block::from_fn(|a, c| (a * 5 + c) as f64 / 3.0 - 1e-300);
        assert_eq!(block_from_row_major(&block_to_row_major(&b)), b);
        assert_eq!(block_to_row_major(&b)[7], b[(1, 2)], "row-major");
        let p = NodeParams {
            gamma: 7.1,
            k: -0.1 - 0.2,
            position: Vector3::new(1.0 / 3.0, -2.0, 1e-310),
        };
        assert_eq!(params_from_wire(&params_to_wire(&p)), p);
        let config = Config::paper();
        let problem = settings::plan_problem(
            &config,
            config.planner.method,
            4,
            Vector3::new(1.0, 2.0, 3.0),
            &[p, p],
            &[2.5, 3.5],
            &[b, b.transpose()],
        );
        let wire = Problem::of(9, 1, &problem);
        assert_eq!((wire.seq, wire.agent, wire.sensors), (9, 1, 2));
        assert_eq!(wire.plan_problem(&config), problem);
        let node = PlanNode {
            params: p,
            noise_var: 2.5,
            information: b,
        };
        assert_eq!(problem.nodes[0], node);
    }
}
