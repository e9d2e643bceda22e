//! The flight-controller link with the core API only: a PX4-style flight controller (NED
//! world, FRD attitude) sends its state over a serial line, the co-processor plans on a depth
//! frame and answers with the plan, the flight controller samples it.
//!
//! `cargo run -p yopo-core --example link_loop`
//!
//! The "serial line" is a pair of in-memory byte queues implementing `embedded-io`
//! `Read`/`Write`, as a HAL's UART would; the model is the seeded tiny synthetic one, so the
//! trajectory means nothing. On a target, both ends are the same calls with the HAL's UART.
#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::indexing_slicing,
    clippy::panic
)]

use std::cell::RefCell;
use std::collections::VecDeque;
use std::convert::Infallible;
use std::rc::Rc;

use yopo_core::blob::Model;
use yopo_core::config::PlannerConfig;
use yopo_core::link::convert::{F32x3, Quaternion, WorldFrame, WorldState};
use yopo_core::link::uart::UartLink;
use yopo_core::link::{Message, PlanMsg, StateMsg, DECODER_BUFFER_LEN};
use yopo_core::nn::synth::{tiny_model, TINY_WEIGHTS_BYTES};
use yopo_core::planner::Planner;
use yopo_core::preprocess::{DepthEncoding, DepthFrame};

/// One end of an in-memory serial line.
struct Port {
    rx: Rc<RefCell<VecDeque<u8>>>,
    tx: Rc<RefCell<VecDeque<u8>>>,
}

impl embedded_io::ErrorType for Port {
    type Error = Infallible;
}
impl embedded_io::Read for Port {
    fn read(&mut self, buf: &mut [u8]) -> Result<usize, Infallible> {
        let mut rx = self.rx.borrow_mut();
        let n = buf.len().min(rx.len());
        for (b, v) in buf.iter_mut().zip(rx.drain(..n)) {
            *b = v;
        }
        Ok(n)
    }
}
impl embedded_io::Write for Port {
    fn write(&mut self, buf: &[u8]) -> Result<usize, Infallible> {
        self.tx.borrow_mut().extend(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> Result<(), Infallible> {
        Ok(())
    }
}

fn v(x: f32, y: f32, z: f32) -> F32x3 {
    F32x3 { x, y, z }
}

fn main() {
    let (a, b) = (Rc::default(), Rc::default());
    let fc_port = Port {
        rx: Rc::clone(&a),
        tx: Rc::clone(&b),
    };
    let co_port = Port { rx: b, tx: a };
    let (mut fc_buf, mut co_buf) = ([0u8; DECODER_BUFFER_LEN], [0u8; DECODER_BUFFER_LEN]);
    let mut fc = UartLink::new(fc_port, &mut fc_buf);
    let mut co = UartLink::new(co_port, &mut co_buf);

    // Flight controller: heading east (yaw +90 deg about NED down) at 3 m/s, 2 m up, goal 25 m
    // east. The state message carries it in the FLU body frame.
    let h = core::f32::consts::FRAC_1_SQRT_2;
    let estimate = WorldState {
        frame: WorldFrame::Ned,
        attitude: Quaternion::new(h, 0.0, 0.0, h),
        position: v(0.0, 0.0, -2.0),
        velocity: v(0.0, 3.0, 0.0),
        acceleration: v(0.0, 0.0, 0.0),
        goal: v(0.0, 25.0, -2.0),
    };
    let state = StateMsg::from_world(0, 1_000_000, &estimate).unwrap();
    println!(
        "fc: state #{} vel {:?} goal {:?} (FLU body)",
        state.seq, state.vel, state.goal
    );
    fc.send(&Message::State(state)).unwrap();

    // Co-processor: the state arrives; plan on a depth frame (a wall at 6 m, 16UC1 mm).
    let Message::State(got) = co.recv().unwrap() else {
        panic!("expected a state")
    };
    let mut weights = vec![0u8; TINY_WEIGHTS_BYTES];
    let mut blob = vec![0u8; TINY_WEIGHTS_BYTES + 16 * 1024];
    let n = tiny_model(42, 1, &mut weights, &mut blob).unwrap();
    let mut planner = Planner::new(
        PlannerConfig::UPSTREAM,
        Model::from_bytes(&blob[..n]).unwrap(),
    )
    .unwrap();
    let mut arena = vec![0u8; planner.arena_bytes()];
    let depth: Vec<u8> = (0..160 * 90).flat_map(|_| 6000u16.to_le_bytes()).collect();
    let frame = DepthFrame {
        width: 160,
        height: 90,
        encoding: DepthEncoding::Mono16Mm,
        step: 0,
        big_endian: false,
        data: &depth,
    };
    let plan = planner.plan(&mut arena, &frame, &got.state()).unwrap().plan;
    co.send(&Message::Plan(PlanMsg::from_plan(0, &got, &plan)))
        .unwrap();

    // Flight controller: the plan arrives; sample it 50 ms after the state it was made from.
    let Message::Plan(p) = fc.recv().unwrap() else {
        panic!("expected a plan")
    };
    let now_us = p.state_timestamp_us + 50_000;
    assert!(p.is_current(now_us));
    let (pva, _) = p.plan().sample(p.age_s(now_us));
    println!(
        "fc: plan #{} from state #{}: anchor {}, {:.2} s; at +50 ms: p {:?} m, v {:?} m/s (FLU body at the state)",
        p.seq,
        p.state_seq,
        p.anchor,
        p.plan().duration(),
        pva.p,
        pva.v
    );
    assert_eq!(p.plan(), plan, "the plan crossed the link bit for bit");
    println!("link: fc {:?}, co-processor {:?}", fc.stats(), co.stats());
}
