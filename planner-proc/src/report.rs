//! `planner.json`: what the planner's run did.

use planner::node::PlannerNode;
use shared_types::report::planner::Planner;

/// The fields of `planner.json` (the common fields are added by `process::write_report`):
/// the run ended by `outcome`; `min_clearance`: the path's closest clearance of a tree, m.
pub fn fields(node: &PlannerNode, outcome: &str, min_clearance: f64) -> Planner {
    Planner {
        outcome: outcome.to_string(),
        published: node.published(),
        next_tick: node.next_tick(),
        requests: node.requests(),
        f_ref: node.planner().slalom().frequency(),
        min_clearance_m: min_clearance,
    }
}
