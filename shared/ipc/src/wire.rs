//! Every conversion between the wire types and the core's: the one place that knows how a 5×5
//! block, a node's parameters, a plan and a planning problem are laid out in a message.

use crate::{Estimate, Problem, WirePlan, MAX_AGENTS, MAX_DEPTH, MAX_HORIZON, MAX_SENSORS};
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
        (self.len > 0 && self.len as usize <= MAX_DEPTH).then_some(Best {
            cost: self.cost,
            moves: self.moves,
            len: self.len as usize,
        })
    }
}

impl Problem {
    /// The wire form of the search over `team` — one problem for one agent's search, several
    /// (one per agent, on the same information) for a joint search — whose first agent is
    /// `agent`, sequence number `seq`.
    pub fn of(seq: u64, agent: usize, team: &[PlanProblem]) -> Self {
        let mut m = Problem {
            seq,
            step: team.first().map_or(0, |p| p.step as u64),
            agent: agent as u32,
            sensors: team.first().map_or(0, |p| p.nodes.len() as u32),
            agents: team.len().min(MAX_AGENTS) as u32,
            keep_away_len: [0; MAX_HORIZON],
            positions: [[0.0; 3]; MAX_AGENTS],
            keep_away: [[[0.0; 3]; MAX_AGENTS]; MAX_HORIZON],
            params: [[0.0; 5]; MAX_SENSORS],
            noise_var: [0.0; MAX_SENSORS],
            information: [[0.0; 25]; MAX_SENSORS],
        };
        for (slot, p) in m.positions.iter_mut().zip(team) {
            *slot = [p.position.x, p.position.y, p.position.z];
        }
        let Some(first) = team.first() else {
            return m;
        };
        for (i, others) in first.keep_away.iter().take(MAX_HORIZON).enumerate() {
            for (slot, x) in m.keep_away[i].iter_mut().zip(others) {
                *slot = [x.x, x.y, x.z];
            }
            m.keep_away_len[i] = others.len().min(MAX_AGENTS) as u32;
        }
        for (j, n) in first.nodes.iter().enumerate().take(MAX_SENSORS) {
            m.params[j] = params_to_wire(&n.params);
            m.noise_var[j] = n.noise_var;
            m.information[j] = block_to_row_major(&n.information);
        }
        m
    }

    /// The planning problems this message describes, one per agent of its search, under the
    /// run's config.
    pub fn problems(&self, config: &Config) -> Vec<PlanProblem> {
        let n = (self.sensors as usize).min(MAX_SENSORS);
        let (params, info) = nodes_from_wire(&self.params, &self.information, n);
        let keep_away: Vec<Vec<Vector3<f64>>> = self
            .keep_away
            .iter()
            .zip(self.keep_away_len)
            .map(|(row, len)| {
                row[..(len as usize).min(MAX_AGENTS)]
                    .iter()
                    .map(|&x| Vector3::from(x))
                    .collect()
            })
            .collect();
        let used = keep_away
            .iter()
            .rposition(|r| !r.is_empty())
            .map_or(0, |i| i + 1);
        let agents = (self.agents as usize).clamp(1, MAX_AGENTS);
        self.positions[..agents]
            .iter()
            .map(|&x| {
                let mut p = settings::plan_problem(
                    config,
                    config.planner.method,
                    self.step as usize,
                    Vector3::from(x),
                    &params,
                    &self.noise_var[..n],
                    &info,
                );
                p.keep_away = keep_away[..used].to_vec();
                p
            })
            .collect()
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
        let wire = Problem::of(9, 1, std::slice::from_ref(&problem));
        assert_eq!(
            (wire.seq, wire.agent, wire.sensors, wire.agents),
            (9, 1, 2, 1)
        );
        assert_eq!(wire.problems(&config), std::slice::from_ref(&problem));
        let mut other = problem.clone();
        other.position = Vector3::new(-4.0, 5.5, 60.0);
        let mut first = problem.clone();
        first.keep_away = vec![vec![Vector3::new(1.0, 2.0, 3.0)], vec![]];
        let team = Problem::of(10, 0, &[first.clone(), other.clone()]);
        let back = team.problems(&config);
        assert_eq!(back.len(), 2);
        assert_eq!(back[0].keep_away, [vec![Vector3::new(1.0, 2.0, 3.0)]]);
        assert_eq!(back[1].position, other.position);
        let node = PlanNode {
            params: p,
            noise_var: 2.5,
            information: b,
        };
        assert_eq!(problem.nodes[0], node);
    }
}
