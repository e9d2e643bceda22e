//! The host and the core agree on the planner configuration.

use yopo_core::config::{PlannerConfig, HEAD_CHANNELS, N_ANCHORS};

#[test]
fn upstream_contract_constants() {
    assert_eq!(N_ANCHORS, 15);
    assert_eq!(HEAD_CHANNELS, 35);
    PlannerConfig::default().validate().unwrap();
}
