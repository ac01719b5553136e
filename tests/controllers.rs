//! Every control law of the thesis balances the simulated robot through a push, in the full
//! five-process pipeline in lockstep.

mod common;

use common::*;

fn balance_with(law_section: &str, tag: &str) -> Summary {
    let dir = scratch(tag);
    let file = dir.join("law.toml");
    std::fs::write(
        &file,
        format!(
            "[run]\nclock = \"lockstep\"\nduration_s = 6.0\n\
             [controller]\n{law_section}\n\
             [plant]\ninitial_state = [0.0, 0.0, 0.02, 0.0]\n\
             [[plant.disturbance]]\nat_s = 1.5\nduration_s = 0.1\ntorque_nm = 1.5\n"
        ),
    )
    .unwrap();
    let (out, s) = launch(&file, &[], &dir, tag);
    assert!(out.status.success(), "{tag}: {}", text(&out));
    assert_eq!(s.outcome, Outcome::Completed, "{tag}: {s:#?}");
    let max = s.max_abs_tilt_rad.unwrap();
    assert!(max < 0.2, "{tag}: fell over, max |θ2| {max}");
    let push = &s.pushes[0];
    let settle = push.settle_time_s;
    assert!(
        settle.is_some_and(|t| t < 3.0),
        "{tag}: not settled within 3 s of the push: {push:#?}"
    );
    assert_eq!(s.disarm_events, Some(0), "{tag}");
    s
}

#[test]
fn lqr_on_the_full_state() {
    balance_with("law = \"lqr\"", "lqr");
}

#[test]
fn lqr_on_the_balance_only_state() {
    balance_with(
        "law = \"lqr\"\n[controller.lqr]\nstate = \"balance\"",
        "lqr_balance",
    );
}

#[test]
fn pole_placement_of_the_thesis() {
    balance_with("law = \"pole_placement\"", "poles");
}

#[test]
fn thesis_pid() {
    balance_with("law = \"pid\"", "pid");
}

#[test]
fn thesis_lead_lag_and_the_same_as_a_generic_transfer_function() {
    let a = balance_with("law = \"lead_lag\"", "lead_lag");
    // 3300 (1 + 0.062 s)(1 + 370 s) / (s (1 + 0.02 s)) expanded.
    let b = balance_with(
        "law = \"transfer_function\"\n[controller.transfer_function]\n\
         num = [75702.0, 1221204.6, 3300.0]\nden = [0.02, 1.0, 0.0]",
        "tf",
    );
    assert_eq!(a.trajectory_digest, b.trajectory_digest);
    assert!(a.trajectory_digest.is_some());
}

#[test]
fn manual_gains() {
    balance_with(
        "law = \"manual\"\n[controller.manual]\ngains = [-2.47, -3.36, -82.8, -14.8]",
        "manual",
    );
}
