//! Both ends of `yopo link-peer` over loopback TCP: the fake flight controller's states reach
//! the int8 planner, every plan comes back bit for bit, heartbeats flow both ways, noise
//! injected on the socket costs only the noise, states that stop bring the timeout fault
//! and a braking plan, an inference over its budget is reported, and a model that fails its
//! boot self-test never plans.
use clap::Parser;
use std::net::{TcpListener, TcpStream};
use yopo_core::blob::{checksum, Model};
use yopo_core::link::{encode, FaultCode, Health, Message, MAX_ENCODED_FRAME};
use yopo_core::self_test::KNOWN_ANSWER_BYTES;
use yopo_host::cli::link_peer::{fly, serve, FcReport, LinkPeerArgs, PlannerReport};
use yopo_host::model::arch::repo_path;

#[derive(Parser)]
struct Cli {
    #[command(flatten)]
    args: LinkPeerArgs,
}

fn args(argv: &[&str]) -> LinkPeerArgs {
    let mut full = vec!["link-peer", "--quiet"];
    full.extend_from_slice(argv);
    Cli::parse_from(full).args
}

/// Runs the planner end with `planner` arguments and the flight-controller end with `fc`
/// arguments (roles and the address added here) over a fresh loopback socket.
fn pair(planner: &[&str], fc: &[&str]) -> (PlannerReport, FcReport) {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap().to_string();
    let mut p = vec!["--role", "planner"];
    p.extend_from_slice(planner);
    let planner_args = args(&p);
    let planner = std::thread::spawn(move || serve(&listener, &planner_args));
    let mut f = vec!["--role", "fc", "--addr", &addr];
    f.extend_from_slice(fc);
    let fc = fly(TcpStream::connect(&addr).unwrap(), &args(&f)).unwrap();
    (planner.join().unwrap().unwrap(), fc)
}

fn wire(m: &Message) -> Vec<u8> {
    let mut out = [0u8; MAX_ENCODED_FRAME];
    let n = encode(m, &mut out).unwrap();
    out[..n].to_vec()
}

#[test]
fn planner_and_flight_controller_over_loopback_tcp() {
    // States time out only after a minute: every plan here is made from a state. 40 states at
    // 200 Hz, noise before every 7th: 4 plans expected.
    let (planner, fc) = pair(
        &["--states-per-frame", "10", "--state-timeout-ms", "60000"],
        &[
            "--states",
            "40",
            "--rate-hz",
            "200",
            "--expect-plans",
            "4",
            "--linger-ms",
            "20000",
            "--inject-garbage",
            "7",
        ],
    );

    assert_eq!(fc.states, 40);
    assert_eq!(planner.states, 40, "every state survived the noise");
    assert_eq!(fc.garbage_bursts, 5);
    assert_eq!(
        planner.stats.rx_errors, 5,
        "one refused frame per noise burst"
    );
    assert_eq!(planner.plans.len(), 4);
    assert_eq!(fc.plans.len(), 4);
    for (sent, got) in planner.plans.iter().zip(&fc.plans) {
        assert_eq!(wire(&Message::Plan(*sent)), wire(&Message::Plan(*got)));
    }
    for (k, p) in fc.plans.iter().enumerate() {
        assert_eq!(p.seq, k as u32);
        assert_eq!(
            p.state_seq,
            10 * k as u32 + 9,
            "planned from every 10th state"
        );
        let plan = p.plan();
        assert!(plan.duration() > 0.0);
        let (start, _) = plan.sample(0.0);
        assert_eq!(start.p, [0.0; 3], "plans start at the vehicle");
        assert!(
            (start.v[0] - 2.0).abs() < 1e-4,
            "from the state's body velocity"
        );
        assert!(p.control.iter().flatten().flatten().all(|c| c.is_finite()));
    }
    assert_eq!(fc.latencies_us.len(), 4);
    assert!(!fc.heartbeats.is_empty() && planner.heartbeats >= 4);
    assert_eq!(fc.stats.rx_errors, 0);
}

/// A flight controller that stops sending states: after the 50 ms timeout the planner reports
/// `StateTimeout` and sends a braking plan from the last state, repeated every 500 ms.
#[test]
fn a_planner_without_states_reports_the_timeout_and_sends_a_stop() {
    // 5 states at 100 Hz, then silence for 1.2 s (heartbeats only).
    let (planner, fc) = pair(
        &["--states-per-frame", "1000"],
        &["--states", "5", "--rate-hz", "100", "--linger-ms", "1200"],
    );

    assert_eq!((planner.states, planner.plans.len()), (5, 0));
    let timeouts: Vec<_> = fc
        .faults
        .iter()
        .filter(|f| f.code == FaultCode::StateTimeout)
        .collect();
    assert!(
        (2..=4).contains(&timeouts.len()),
        "one alarm, repeated every 500 ms: {timeouts:?}"
    );
    assert!(timeouts.iter().all(|f| f.detail >= 50), "{timeouts:?}");
    assert_eq!(fc.plans.len() as u32, planner.braking_plans);
    assert_eq!(fc.plans.len(), timeouts.len(), "a stop with every alarm");
    for p in &fc.plans {
        let plan = p.plan();
        assert!(plan.flags.braking);
        assert_eq!(p.state_seq, 4, "from the last state");
        let (start, _) = plan.sample(0.0);
        assert!((start.v[0] - 2.0).abs() < 1e-4, "{:?}", start.v);
        let (end, _) = plan.sample(plan.duration());
        assert!(end.v.iter().all(|v| v.abs() < 1e-3), "rests: {:?}", end.v);
    }
    assert_eq!(fc.planner_lost, 0, "the planner kept heartbeating");
}

/// With an inference budget of 0 ms every inference overruns: each plan comes with an
/// `InferenceOverrun` fault carrying its length, and the planner's heartbeats say `Degraded`.
#[test]
fn an_inference_over_its_budget_is_reported_with_its_plan() {
    let (planner, fc) = pair(
        &[
            "--states-per-frame",
            "10",
            "--state-timeout-ms",
            "60000",
            "--inference-budget-ms",
            "0",
        ],
        &[
            "--states",
            "30",
            "--rate-hz",
            "100",
            "--expect-plans",
            "3",
            "--linger-ms",
            "20000",
        ],
    );

    assert!(planner.self_test_passed);
    assert_eq!((planner.plans.len(), planner.overruns), (3, 3));
    let overruns: Vec<_> = fc
        .faults
        .iter()
        .filter(|f| f.code == FaultCode::InferenceOverrun)
        .collect();
    assert_eq!(overruns.len(), 3, "{:?}", fc.faults);
    assert!(overruns.iter().all(|f| f.detail > 0), "{overruns:?}");
    assert_eq!(fc.plans.len(), 3, "the plans are still sent");
    assert!(
        fc.heartbeats.iter().any(|h| h.health == Health::Degraded),
        "{:?}",
        fc.heartbeats
    );
}

/// A blob whose known answer does not match its weights (weights rewritten with a valid CRC):
/// the planner refuses to plan, and says so with `ModelInvalid` (detail 1) and `Failed`.
#[test]
fn a_model_that_fails_its_self_test_never_plans() {
    let mut blob = std::fs::read(repo_path("weights/compact-random.blob")).unwrap();
    let model = Model::from_bytes(&blob).unwrap();
    let weights_start = blob.len() - model.weights().len() - KNOWN_ANSWER_BYTES;
    let at = (weights_start..blob.len())
        .find(|&i| blob[i] ^ 0x40 != 0x80)
        .unwrap();
    blob[at] ^= 0x40;
    let crc = checksum(&blob).unwrap();
    blob[16..20].copy_from_slice(&crc.to_le_bytes());
    let dir = std::env::temp_dir().join(format!("yopo-link-peer-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("flipped.blob");
    std::fs::write(&path, &blob).unwrap();

    let blob_arg = path.to_str().unwrap().to_string();
    let (planner, fc) = pair(
        &[
            "--blob",
            &blob_arg,
            "--states-per-frame",
            "5",
            "--state-timeout-ms",
            "60000",
        ],
        &["--states", "20", "--rate-hz", "100", "--linger-ms", "300"],
    );
    std::fs::remove_dir_all(&dir).unwrap();

    assert!(!planner.self_test_passed);
    assert_eq!((planner.states, planner.plans.len()), (20, 0));
    assert!(fc.plans.is_empty());
    assert!(!fc.faults.is_empty());
    assert!(
        fc.faults
            .iter()
            .all(|f| f.code == FaultCode::ModelInvalid && f.detail == 1),
        "{:?}",
        fc.faults
    );
    assert!(fc.heartbeats.iter().all(|h| h.health == Health::Failed));
}
