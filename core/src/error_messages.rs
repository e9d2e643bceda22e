//! Every error variant of the crate prints a sentence a person can read: not empty, no
//! `{`/`}` of a `Debug` form, not starting with the variant's name; nested errors show the
//! inner error's text and return it as `source()`. Formatted into a fixed `heapless::String`.
//!
//! Each test lists one value of every variant and maps it to its index with an exhaustive
//! `match`: a new variant does not compile here until it is listed, and a listed index that no
//! value reaches fails the test.

use crate::blob::BlobError;
use crate::camera::{Axis, CameraError, CameraField};
use crate::config::ConfigError;
use crate::link::convert::ConvertError;
use crate::link::spi::SpiError;
use crate::link::uart::UartError;
use crate::link::watch::StateRefusal;
use crate::link::LinkError;
use crate::memory::MemoryError;
use crate::minco::MincoError;
use crate::nn::arena::ArenaError;
use crate::nn::exec::RunError;
use crate::nn::graph::GraphError;
use crate::nn::reference::KernelError;
use crate::observe::ObserveError;
use crate::planner::PlannerError;
use crate::preprocess::PreprocessError;
use crate::self_test::SelfTestError;
use core::error::Error;
use core::fmt::{Debug, Display, Write};
use heapless::String;

type Text = String<512>;

fn display(e: &impl Display) -> Text {
    let mut s = Text::new();
    write!(s, "{e}").expect("the message fits 512 bytes");
    s
}

/// Checks one value's message and returns it.
fn readable<E: Display + Debug + Error>(e: &E) -> Text {
    let text = display(e);
    let mut debug = Text::new();
    let _ = write!(debug, "{e:?}"); // truncated is fine: only the variant name is used
    let variant = debug
        .split(|c: char| !(c.is_alphanumeric() || c == '_'))
        .next()
        .unwrap_or("");
    assert!(!text.is_empty(), "{debug}: empty message");
    assert!(!text.contains(['{', '}']), "{debug}: {text}");
    assert_ne!(text, debug, "the message is the Debug form");
    assert!(
        variant.is_empty() || !text.starts_with(variant),
        "{debug}: message starts with the variant name: {text}"
    );
    let mut call = String::<64>::new();
    let _ = write!(call, "{variant}(");
    assert!(!text.contains(call.as_str()), "{debug}: {text}");
    text
}

/// Checks every value of `all` and that together they reach all `N` variant indices.
fn check_all<E: Display + Debug + Error, const N: usize>(all: &[E], index: impl Fn(&E) -> usize) {
    let mut seen = [false; N];
    for e in all {
        readable(e);
        seen[index(e)] = true;
    }
    let missing = seen.iter().position(|s| !s);
    assert_eq!(
        missing, None,
        "variant index {missing:?} has no value in the list"
    );
}

/// `outer` prints `inner`'s message and has it as source (`inner` may be a foreign error,
/// e.g. `embedded-io`'s `ErrorKind`, whose `Display` is its variant name).
fn nests<O: Display + Debug + Error>(outer: &O, inner: &impl Display) {
    let (o, i) = (readable(outer), display(inner));
    assert!(o.contains(i.as_str()), "{o} does not show {i}");
    let source = outer.source().expect("a nested error has a source");
    assert_eq!(display(&source), i);
}

#[test]
fn run_error() {
    let all = [
        RunError::ArenaTooSmall {
            need: 4096,
            have: 100,
        },
        RunError::DepthLength {
            expected: 15360,
            found: 3,
        },
        RunError::NonFiniteObservation {
            cell: 4,
            channel: 2,
        },
        RunError::Kernel {
            op: 3,
            error: KernelError::Shape,
        },
        RunError::Corrupt { op: 9 },
    ];
    check_all::<_, 5>(&all, |e| match e {
        RunError::ArenaTooSmall { .. } => 0,
        RunError::DepthLength { .. } => 1,
        RunError::NonFiniteObservation { .. } => 2,
        RunError::Kernel { .. } => 3,
        RunError::Corrupt { .. } => 4,
    });
    assert!(readable(&all[0]).contains("4096 bytes"));
    nests(&all[3], &KernelError::Shape);
}

#[test]
fn arena_and_kernel_errors() {
    check_all::<_, 3>(
        &[
            ArenaError::Capacity,
            ArenaError::Overflow,
            ArenaError::TooLarge,
        ],
        |e| match e {
            ArenaError::Capacity => 0,
            ArenaError::Overflow => 1,
            ArenaError::TooLarge => 2,
        },
    );
    check_all::<_, 2>(&[KernelError::Shape, KernelError::Quant], |e| match e {
        KernelError::Shape => 0,
        KernelError::Quant => 1,
    });
}

#[test]
fn graph_error() {
    use GraphError::*;
    let all = [
        UnsupportedGraphVersion { found: 7 },
        Empty,
        TensorCount {
            expected: 5,
            found: 4,
        },
        BadShape { tensor: 3 },
        BadScale { tensor: 3 },
        InputShape { tensor: 0 },
        InputShape { tensor: 1 },
        OutputShape,
        BadInput { op: 2, tensor: 9 },
        BadGeometry { op: 2 },
        ShapeMismatch { op: 2 },
        TooManyTaps { op: 2 },
        RegionOutOfBounds { op: 2 },
        RegionLength {
            op: 2,
            expected: 64,
            found: 60,
        },
        Misaligned { op: 2 },
        WeightOutOfRange { op: 2 },
        BadRequant { op: 2, channel: 5 },
        BiasOutOfRange { op: 2, channel: 5 },
        BadActivation { op: 2 },
    ];
    check_all::<_, 18>(&all, |e| match e {
        UnsupportedGraphVersion { .. } => 0,
        Empty => 1,
        TensorCount { .. } => 2,
        BadShape { .. } => 3,
        BadScale { .. } => 4,
        InputShape { .. } => 5,
        OutputShape => 6,
        BadInput { .. } => 7,
        BadGeometry { .. } => 8,
        ShapeMismatch { .. } => 9,
        TooManyTaps { .. } => 10,
        RegionOutOfBounds { .. } => 11,
        RegionLength { .. } => 12,
        Misaligned { .. } => 13,
        WeightOutOfRange { .. } => 14,
        BadRequant { .. } => 15,
        BiasOutOfRange { .. } => 16,
        BadActivation { .. } => 17,
    });
    assert!(readable(&InputShape { tensor: 0 }).contains("96 x 160 x 1"));
    assert!(readable(&InputShape { tensor: 1 }).contains("3 x 5 x 9"));
    assert!(readable(&BadRequant { op: 2, channel: 5 }).contains("-31..=30"));
}

#[test]
fn blob_error() {
    let graph = GraphError::TooManyTaps { op: 1 };
    let all = [
        BlobError::TooShort { len: 3 },
        BlobError::BadMagic,
        BlobError::UnsupportedVersion { found: 2 },
        BlobError::BadFlags { found: 0x10 },
        BlobError::KnownAnswerLength {
            expected: 525,
            found: 4,
        },
        BlobError::LengthMismatch {
            expected: 100,
            found: 99,
        },
        BlobError::CrcMismatch {
            stored: 0xdead_beef,
            computed: 1,
        },
        BlobError::NonZeroPadding,
        BlobError::HeaderDecode,
        BlobError::TrailingHeaderBytes,
        BlobError::Graph(graph),
        BlobError::Arena(ArenaError::TooLarge),
        BlobError::BufferTooSmall { need: 10, have: 5 },
        BlobError::TooManyOps,
        BlobError::BadArgument,
    ];
    check_all::<_, 15>(&all, |e| match e {
        BlobError::KnownAnswerLength { .. } => 14,
        BlobError::TooShort { .. } => 0,
        BlobError::BadMagic => 1,
        BlobError::UnsupportedVersion { .. } => 2,
        BlobError::BadFlags { .. } => 3,
        BlobError::LengthMismatch { .. } => 4,
        BlobError::CrcMismatch { .. } => 5,
        BlobError::NonZeroPadding => 6,
        BlobError::HeaderDecode => 7,
        BlobError::TrailingHeaderBytes => 8,
        BlobError::Graph(_) => 9,
        BlobError::Arena(_) => 10,
        BlobError::BufferTooSmall { .. } => 11,
        BlobError::TooManyOps => 12,
        BlobError::BadArgument => 13,
    });
    assert!(readable(&all[6]).contains("0xdeadbeef"));
    nests(&BlobError::Graph(graph), &graph);
    nests(
        &BlobError::Arena(ArenaError::Overflow),
        &ArenaError::Overflow,
    );
}

#[test]
fn self_test_error() {
    let run = RunError::ArenaTooSmall { need: 10, have: 4 };
    let blob = BlobError::BadMagic;
    let all = [
        SelfTestError::NoKnownAnswer,
        SelfTestError::Run(run),
        SelfTestError::Mismatch {
            index: 17,
            expected: -3,
            found: 5,
            differing: 40,
        },
        SelfTestError::Blob(blob),
    ];
    check_all::<_, 4>(&all, |e| match e {
        SelfTestError::NoKnownAnswer => 0,
        SelfTestError::Run(_) => 1,
        SelfTestError::Mismatch { .. } => 2,
        SelfTestError::Blob(_) => 3,
    });
    assert!(readable(&all[2]).contains("40 of 525"));
    nests(&SelfTestError::Run(run), &run);
    nests(&SelfTestError::Blob(blob), &blob);
}

#[test]
fn preprocess_error() {
    let all = [
        PreprocessError::UnsupportedSize {
            width: 741,
            height: 500,
        },
        PreprocessError::StrideTooSmall { step: 10, min: 320 },
        PreprocessError::DataTooShort {
            need: 28800,
            have: 12,
        },
        PreprocessError::OutputLength { found: 7 },
        PreprocessError::BadConfig,
        PreprocessError::FrameSizeMismatch {
            width: 640,
            height: 480,
            camera_width: 848,
            camera_height: 480,
        },
    ];
    check_all::<_, 6>(&all, |e| match e {
        PreprocessError::UnsupportedSize { .. } => 0,
        PreprocessError::StrideTooSmall { .. } => 1,
        PreprocessError::DataTooShort { .. } => 2,
        PreprocessError::OutputLength { .. } => 3,
        PreprocessError::BadConfig => 4,
        PreprocessError::FrameSizeMismatch { .. } => 5,
    });
    assert_eq!(
        readable(&all[0]),
        "depth frame 741x500 is not a supported size (160x90, 160x96, 480x270 or 640x480); \
         other cameras need their intrinsics"
    );
}

#[test]
fn camera_error() {
    let all = [
        CameraError::SizeOutOfRange {
            width: 32,
            height: 24,
        },
        CameraError::NotFinite {
            field: CameraField::Fy,
        },
        CameraError::OutOfRange {
            field: CameraField::Fx,
            value: -3.0,
        },
        CameraError::OutOfRange {
            field: CameraField::Pitch,
            value: 1.2,
        },
        CameraError::OutOfRange {
            field: CameraField::UnitsPerMetre,
            value: 1e-36,
        },
        CameraError::PrincipalPointOutside {
            field: CameraField::Cx,
            value: 900.0,
        },
        CameraError::FieldOfViewTooNarrow {
            axis: Axis::Columns,
            covered: 0.31,
        },
    ];
    check_all::<_, 5>(&all, |e| match e {
        CameraError::SizeOutOfRange { .. } => 0,
        CameraError::NotFinite { .. } => 1,
        CameraError::OutOfRange { .. } => 2,
        CameraError::PrincipalPointOutside { .. } => 3,
        CameraError::FieldOfViewTooNarrow { .. } => 4,
    });
    assert!(readable(&all[1]).contains("fy"));
    assert!(readable(&all[2]).contains("fx = -3"));
    assert!(readable(&all[3]).contains("pitch"));
    assert!(readable(&all[4]).contains("units_per_metre = 0.000000"));
    assert!(readable(&all[4]).contains("between 0.001 and 100000"));
    assert!(readable(&all[6]).contains("31 %"));
}

#[test]
fn link_errors() {
    let postcard = postcard::Error::DeserializeUnexpectedEnd;
    let all = [
        LinkError::Oversize,
        LinkError::Cobs,
        LinkError::Truncated,
        LinkError::BadCrc,
        LinkError::BadVersion(2),
        LinkError::UnknownMessage(0x7f),
        LinkError::Postcard(postcard.clone()),
        LinkError::TrailingBytes,
        LinkError::NonCanonical,
        LinkError::Invalid,
        LinkError::BufferTooSmall,
    ];
    check_all::<_, 11>(&all, |e| match e {
        LinkError::Oversize => 0,
        LinkError::Cobs => 1,
        LinkError::Truncated => 2,
        LinkError::BadCrc => 3,
        LinkError::BadVersion(_) => 4,
        LinkError::UnknownMessage(_) => 5,
        LinkError::Postcard(_) => 6,
        LinkError::TrailingBytes => 7,
        LinkError::NonCanonical => 8,
        LinkError::Invalid => 9,
        LinkError::BufferTooSmall => 10,
    });
    assert!(readable(&LinkError::UnknownMessage(0x7f)).contains("0x7f"));
    nests(&LinkError::Postcard(postcard.clone()), &postcard);

    type Spi = SpiError<embedded_hal::spi::ErrorKind, embedded_hal::digital::ErrorKind>;
    let spi: [Spi; 4] = [
        SpiError::Spi(embedded_hal::spi::ErrorKind::Overrun),
        SpiError::Pin(embedded_hal::digital::ErrorKind::Other),
        SpiError::QueueFull,
        SpiError::Frame(LinkError::BufferTooSmall),
    ];
    check_all::<_, 4>(&spi, |e| match e {
        SpiError::Spi(_) => 0,
        SpiError::Pin(_) => 1,
        SpiError::QueueFull => 2,
        SpiError::Frame(_) => 3,
    });
    assert!(readable(&spi[0]).contains("overrun"));
    nests(&spi[3], &LinkError::BufferTooSmall);

    type Uart = UartError<embedded_io::ErrorKind>;
    let uart: [Uart; 3] = [
        UartError::Io(embedded_io::ErrorKind::TimedOut),
        UartError::Eof,
        UartError::Frame(LinkError::BadCrc),
    ];
    check_all::<_, 3>(&uart, |e| match e {
        UartError::Io(_) => 0,
        UartError::Eof => 1,
        UartError::Frame(_) => 2,
    });
    nests(&uart[0], &embedded_io::ErrorKind::TimedOut);
    nests(&uart[2], &LinkError::BadCrc);

    check_all::<_, 2>(
        &[ConvertError::NonFinite, ConvertError::DegenerateQuaternion],
        |e| match e {
            ConvertError::NonFinite => 0,
            ConvertError::DegenerateQuaternion => 1,
        },
    );

    let refusals = [
        StateRefusal::NotFinite,
        StateRefusal::Backwards {
            last_us: 5,
            got_us: 5,
        },
        StateRefusal::Jump {
            latest_us: 60,
            got_us: 90,
        },
    ];
    check_all::<_, 3>(&refusals, |e| match e {
        StateRefusal::NotFinite => 0,
        StateRefusal::Backwards { .. } => 1,
        StateRefusal::Jump { .. } => 2,
    });
    assert_eq!(
        readable(&refusals[2]).as_str(),
        "the state's timestamp 90 us jumps past the latest expected, 60 us"
    );
}

#[test]
fn config_observe_minco_and_planner_errors() {
    let config = ConfigError::NotPositive("deploy_speed");
    check_all::<_, 2>(&[config, ConfigError::OutOfRange("topk")], |e| match e {
        ConfigError::NotPositive(_) => 0,
        ConfigError::OutOfRange(_) => 1,
    });
    assert!(readable(&config).contains("deploy_speed"));

    let observe = [
        ObserveError::NonFinite("vel"),
        ObserveError::Overflow("goal"),
        ObserveError::Config(config),
    ];
    check_all::<_, 3>(&observe, |e| match e {
        ObserveError::NonFinite(_) => 0,
        ObserveError::Overflow(_) => 1,
        ObserveError::Config(_) => 2,
    });
    nests(&observe[2], &config);

    check_all::<_, 4>(
        &[
            MincoError::NonFinite,
            MincoError::Duration,
            MincoError::Scale,
            MincoError::Overflow,
        ],
        |e| match e {
            MincoError::NonFinite => 0,
            MincoError::Duration => 1,
            MincoError::Scale => 2,
            MincoError::Overflow => 3,
        },
    );
    assert!(readable(&MincoError::Duration).contains("0.001 s to 1000 s"));

    let frame = PreprocessError::UnsupportedSize {
        width: 741,
        height: 500,
    };
    let run = RunError::Corrupt { op: 1 };
    let planner = [
        PlannerError::Config(config),
        PlannerError::Preprocess(frame),
        PlannerError::Observe(observe[0]),
        PlannerError::ArenaTooSmall { need: 8, have: 4 },
        PlannerError::Run(run),
        PlannerError::Camera(CameraError::NotFinite {
            field: CameraField::Cy,
        }),
        PlannerError::Memory(MemoryError::BadPose),
    ];
    check_all::<_, 7>(&planner, |e| match e {
        PlannerError::Config(_) => 0,
        PlannerError::Preprocess(_) => 1,
        PlannerError::Observe(_) => 2,
        PlannerError::ArenaTooSmall { .. } => 3,
        PlannerError::Run(_) => 4,
        PlannerError::Camera(_) => 5,
        PlannerError::Memory(_) => 6,
    });
    nests(&planner[6], &MemoryError::BadPose);
    check_all::<_, 3>(
        &[
            MemoryError::OutOfRange("keep_s"),
            MemoryError::BadPose,
            MemoryError::DepthLength { found: 3 },
        ],
        |e| match e {
            MemoryError::OutOfRange(_) => 0,
            MemoryError::BadPose => 1,
            MemoryError::DepthLength { .. } => 2,
        },
    );
    assert!(readable(&MemoryError::OutOfRange("keep_s")).contains("keep_s"));
    nests(
        &planner[5],
        &CameraError::NotFinite {
            field: CameraField::Cy,
        },
    );
    nests(&planner[0], &config);
    nests(&planner[1], &frame);
    nests(&planner[2], &observe[0]);
    nests(&planner[4], &run);
    assert!(PlannerError::ArenaTooSmall { need: 8, have: 4 }
        .source()
        .is_none());
}
