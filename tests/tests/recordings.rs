//! Recordings written by independent tools (PyPI `rosbags`, `mcap`; see
//! `tests/data/make_fixtures.py`) and real PCL depth TIFFs decode to their documented values;
//! MCAPs written by `yopo record` read back identical.

use std::path::PathBuf;

use yopo_host::recording::mcap_io::McapRecorder;
use yopo_host::recording::msgs::{CameraInfoMsg, OdometryMsg};
use yopo_host::recording::tiff::{read_depth_tiff, PclIntrinsics};
use yopo_host::recording::wire::Header;
use yopo_host::recording::{Contents, Depth, Format, Recording};

const T0: u64 = 1_700_000_000 * 1_000_000_000;
const DT: u64 = 100_000_000;
const W: usize = 8;
const H: usize = 6;

fn data(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("data")
        .join(name)
}

fn pcl_dir() -> PathBuf {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data/pcl");
    assert!(
        p.is_dir(),
        "{} missing: the real PCL depth frames (tests/data/pcl/PROVENANCE.md) are needed",
        p.display()
    );
    p
}

fn read(name: &str) -> (Format, Contents) {
    let rec = Recording::open(data(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
    let c = rec
        .read_all(false)
        .unwrap_or_else(|e| panic!("{name}: {e}"));
    (rec.format(), c)
}

/// The documented fixture content (make_fixtures.py docstring), recomputed here.
fn check_fixture(name: &str, format: Format) {
    let (f, c) = read(name);
    assert_eq!(f, format, "{name}");
    assert!(c.errors.is_empty(), "{name}: {:?}", c.errors);
    // Three rgb8 images are skipped, nothing else.
    assert_eq!(c.skipped.len(), 1, "{name}: {:?}", c.skipped);
    let (what, n) = c.skipped.iter().next().unwrap();
    assert!(
        what.starts_with("/camera/color/image_raw") && what.contains("rgb8"),
        "{what}"
    );
    assert_eq!(*n, 3);

    let mm: Vec<_> = c
        .frames
        .iter()
        .filter(|f| f.topic == "/camera/depth/image_rect_raw")
        .collect();
    let m: Vec<_> = c
        .frames
        .iter()
        .filter(|f| f.topic == "/camera/depth/metric")
        .collect();
    assert_eq!((mm.len(), m.len(), c.frames.len()), (3, 3, 6), "{name}");
    for (i, f) in mm.iter().enumerate() {
        let t = T0 + i as u64 * DT;
        assert_eq!((f.time_ns, f.stamp_ns), (t, t as i64), "{name} frame {i}");
        assert_eq!((f.width, f.height), (W as u32, H as u32));
        assert_eq!(f.frame_id, "camera_depth_optical_frame");
        assert_eq!(f.encoding(), "16UC1");
        // Frame 1 has padded rows (step = 2W + 4), frame 2 is big-endian.
        let want: Vec<u16> = (0..H * W)
            .map(|k| {
                let (r, col) = (k / W, k % W);
                if (r, col) == (2, 3) {
                    0
                } else {
                    (500 + 100 * i + 10 * r + col) as u16
                }
            })
            .collect();
        assert_eq!(f.depth, Depth::Mono16Mm(want), "{name} frame {i}");
        assert!((f.invalid_fraction() - 1.0 / 48.0).abs() < 1e-12);
    }
    for (i, f) in m.iter().enumerate() {
        assert_eq!(f.time_ns, T0 + i as u64 * DT);
        let Depth::Float32M(v) = &f.depth else {
            panic!("{name}: 32FC1 expected")
        };
        assert_eq!(v.len(), W * H);
        for (k, &x) in v.iter().enumerate() {
            let (r, col) = (k / W, k % W);
            match (r, col) {
                (0, 0) => assert!(x.is_nan()),
                (5, 7) => assert_eq!(x, f32::INFINITY),
                _ => {
                    // numpy computes in f64 then casts to f32.
                    let want = (0.5 + 0.1 * i as f64 + 0.01 * r as f64 + 0.001 * col as f64) as f32;
                    assert_eq!(x.to_bits(), want.to_bits(), "{name} frame {i} ({r},{col})");
                }
            }
        }
    }
    assert_eq!(c.camera_info.len(), 3);
    for ci in &c.camera_info {
        let i = &ci.info;
        assert_eq!((i.width, i.height), (8, 6));
        assert_eq!(i.distortion_model, "plumb_bob");
        assert_eq!(i.d, vec![0.1, -0.2, 0.001, 0.002, 0.0]);
        assert_eq!(i.k, [4.0, 0.0, 3.5, 0.0, 4.0, 2.5, 0.0, 0.0, 1.0]);
        assert_eq!(i.p[..4], [4.0, 0.0, 3.5, 0.0]);
    }
    assert_eq!(c.odometry.len(), 3);
    for (i, o) in c.odometry.iter().enumerate() {
        let o = &o.odom;
        let a = 0.1 * i as f64;
        assert_eq!(o.header.frame_id, "odom");
        assert_eq!(o.child_frame_id, "base_link");
        assert_eq!(o.position, [1.0 + i as f64, 2.0, 3.0]);
        assert_eq!(o.orientation, [0.0, 0.0, (a / 2.0).sin(), (a / 2.0).cos()]);
        assert_eq!(o.linear, [0.5 * i as f64, 0.25, -0.125]);
        assert_eq!(o.angular, [0.01, 0.02, 0.03 * i as f64]);
    }
}

#[test]
fn rosbag2_mcap_zstd_chunks() {
    check_fixture("ros2_zstd", Format::Mcap);
    // The .mcap inside the directory opens on its own too.
    check_fixture("ros2_zstd/ros2_zstd.mcap", Format::Mcap);
}

#[test]
fn rosbag2_mcap_uncompressed_chunks() {
    check_fixture("ros2_plain", Format::Mcap);
}

#[test]
fn mcap_big_endian_cdr_unchunked() {
    check_fixture("ros2_cdr_be_unchunked.mcap", Format::Mcap);
}

#[test]
fn mcap_ros1_serialization_lz4_chunks() {
    check_fixture("ros1_in_mcap_lz4.mcap", Format::Mcap);
}

#[test]
fn ros1_bags_plain_bz2_lz4() {
    for name in ["ros1_plain.bag", "ros1_bz2.bag", "ros1_lz4.bag"] {
        check_fixture(name, Format::Bag1);
    }
}

#[test]
fn index_hint_counts_all_messages() {
    for name in [
        "ros2_zstd",
        "ros2_cdr_be_unchunked.mcap",
        "ros1_in_mcap_lz4.mcap",
        "ros1_lz4.bag",
    ] {
        let rec = Recording::open(data(name)).unwrap();
        assert_eq!(rec.message_count_hint(), Some(15), "{name}");
        assert_eq!(rec.messages().count(), 15, "{name}");
    }
}

#[test]
fn not_a_recording_is_a_clear_error() {
    let e = Recording::open(data("make_fixtures.py")).err().unwrap();
    assert!(e.to_string().contains("not a recording"), "{e}");
    let e = Recording::open(data("does-not-exist.mcap")).err().unwrap();
    assert!(e.to_string().contains("does-not-exist"), "{e}");
}

#[test]
fn truncated_mcap_reads_complete_records_then_errors() {
    let bytes = std::fs::read(data("ros2_cdr_be_unchunked.mcap")).unwrap();
    let dir = tmp_dir("trunc");
    for cut in [bytes.len() / 3, bytes.len() / 2, bytes.len() - 10] {
        let p = dir.join(format!("cut{cut}.mcap"));
        std::fs::write(&p, &bytes[..cut]).unwrap();
        let rec = Recording::open(&p).unwrap();
        let items: Vec<_> = rec.messages().collect();
        let ok = items.iter().filter(|m| m.is_ok()).count();
        if cut == bytes.len() - 10 {
            // Only the footer is gone: every message is still there.
            assert_eq!(ok, 15, "cut {cut}");
        } else {
            assert!(ok < 15 && ok > 0, "cut {cut}: {ok} messages");
            assert!(items.iter().any(|m| m.is_err()), "cut {cut}: no error");
        }
    }
    let _ = std::fs::remove_dir_all(dir);
}

fn tmp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("yopo-rec-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn pcl_tiffs_decode_to_documented_values() {
    let dir = pcl_dir();
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "tiff"))
        .collect();
    files.sort();
    assert_eq!(files.len(), 3);
    // Centre pixel (row 240, column 320), invalid pixel count, valid range in mm, measured
    // with the tiff crate; PROVENANCE.md documents ~11.6 % invalid and 666-1731 mm overall.
    let want = [
        (854u16, 35_625usize, 671u16, 1713u16),
        (860, 35_805, 671, 1731),
        (869, 35_872, 666, 1713),
    ];
    let mut t_prev = 0;
    for (f, &(centre, invalid, lo, hi)) in files.iter().zip(&want) {
        let fr = read_depth_tiff(f).unwrap();
        assert_eq!((fr.width, fr.height), (640, 480));
        let Depth::Mono16Mm(d) = &fr.depth else {
            panic!("16UC1 expected")
        };
        assert_eq!(d[240 * 640 + 320], centre, "{}", f.display());
        assert_eq!(d.iter().filter(|&&v| v == 0).count(), invalid);
        let frac = fr.invalid_fraction();
        assert!((0.1155..0.1170).contains(&frac), "{frac}");
        let valid = d.iter().copied().filter(|&v| v > 0);
        let range = valid.fold((u16::MAX, 0), |(l, h), v| (l.min(v), h.max(v)));
        assert_eq!(range, (lo, hi), "{}", f.display());
        // Frames are ~0.25 s apart.
        if t_prev != 0 {
            let dt = (fr.time_ns - t_prev) as f64 * 1e-9;
            assert!((0.2..0.3).contains(&dt), "{dt}");
        }
        t_prev = fr.time_ns;
    }
    let intr = PclIntrinsics::read(dir.join("intrinsics.xml")).unwrap();
    assert_eq!(
        (intr.fx, intr.fy, intr.cx, intr.cy, intr.z_factor),
        (525.0, 525.0, 320.0, 240.0, 0.001)
    );
}

#[test]
fn mcap_written_by_yopo_reads_back_identical() {
    let dir = tmp_dir("rt");
    let path = dir.join("rt.mcap");
    let mut rec = McapRecorder::create(&path).unwrap();
    let mut frames = Vec::new();
    for i in 0..4u64 {
        let (w, h) = (16u32, 9u32);
        let n = (w * h) as usize;
        let mm = Depth::Mono16Mm(
            (0..n)
                .map(|k| ((k as u64 * 37 + i * 1000) % 20_001) as u16)
                .collect(),
        );
        let mut m: Vec<f32> = (0..n).map(|k| 0.3 + k as f32 * 0.137 + i as f32).collect();
        m[0] = f32::NAN;
        m[1] = f32::INFINITY;
        m[2] = f32::NEG_INFINITY;
        let m = Depth::Float32M(m);
        let t = T0 + i * 33_333_333;
        rec.write_depth("/d/mm", t, t as i64, "cam_opt", w, h, &mm)
            .unwrap();
        rec.write_depth("/d/m", t, t as i64 - 5, "cam_opt", w, h, &m)
            .unwrap();
        frames.push((t, mm, m));
        let odom = OdometryMsg {
            header: Header {
                stamp_ns: t as i64,
                frame_id: "odom".into(),
            },
            child_frame_id: "base_link".into(),
            position: [i as f64, -0.5, 1.25],
            orientation: [0.0, 0.0, 0.1, (1.0f64 - 0.01).sqrt()],
            linear: [3.0, 0.1 * i as f64, 0.0],
            angular: [0.0, 0.0, 0.2],
        };
        rec.write_odometry("/odom", t, &odom).unwrap();
        let info = CameraInfoMsg {
            header: odom.header.clone(),
            width: w,
            height: h,
            distortion_model: "plumb_bob".into(),
            d: vec![0.0; 5],
            k: [8.0, 0.0, 8.0, 0.0, 8.0, 4.5, 0.0, 0.0, 1.0],
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [8.0, 0.0, 8.0, 0.0, 0.0, 8.0, 4.5, 0.0, 0.0, 0.0, 1.0, 0.0],
        };
        rec.write_camera_info("/info", t, &info).unwrap();
    }
    rec.finish().unwrap();

    let r = Recording::open(&path).unwrap();
    assert_eq!(r.message_count_hint(), Some(16));
    let c = r.read_all(false).unwrap();
    assert!(c.errors.is_empty() && c.skipped.is_empty());
    assert_eq!(c.frames.len(), 8);
    for (t, mm, m) in &frames {
        let got_mm = c
            .frames
            .iter()
            .find(|f| f.topic == "/d/mm" && f.time_ns == *t)
            .unwrap();
        let got_m = c
            .frames
            .iter()
            .find(|f| f.topic == "/d/m" && f.time_ns == *t)
            .unwrap();
        assert!(got_mm.depth.bits_eq(mm));
        assert!(got_m.depth.bits_eq(m));
        assert_eq!(
            (got_m.stamp_ns, got_m.frame_id.as_str()),
            (*t as i64 - 5, "cam_opt")
        );
        assert_eq!((got_mm.width, got_mm.height), (16, 9));
    }
    assert_eq!(c.odometry.len(), 4);
    assert_eq!(c.odometry[3].odom.position, [3.0, -0.5, 1.25]);
    assert_eq!(c.camera_info.len(), 4);
    assert_eq!(c.camera_info[0].info.k[5], 4.5);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn record_from_tiff_reads_back_identical() {
    use clap::Parser;
    use yopo_host::cli::record::{self, RecordArgs};
    use yopo_host::recording::write;
    let dir = tmp_dir("tiff");
    let out = dir.join("pcl.mcap");
    let (dir_s, out_s) = (pcl_dir().display().to_string(), out.display().to_string());
    record::run(RecordArgs::parse_from([
        "record",
        "--from-tiff",
        &dir_s,
        "--out",
        &out_s,
    ]))
    .unwrap();
    let c = Recording::open(&out).unwrap().read_all(false).unwrap();
    let tiffs = yopo_host::recording::tiff::depth_tiffs_in(pcl_dir()).unwrap();
    assert_eq!(c.frames.len(), 6);
    assert_eq!(c.camera_info.len(), 3);
    assert_eq!(
        c.camera_info[0].info.k,
        [525.0, 0.0, 320.0, 0.0, 525.0, 240.0, 0.0, 0.0, 1.0]
    );
    for p in &tiffs {
        let src = read_depth_tiff(p).unwrap();
        let Depth::Mono16Mm(mm) = &src.depth else {
            panic!()
        };
        let mm_back = c
            .frames
            .iter()
            .find(|f| f.topic == write::TOPIC_DEPTH_MM && f.time_ns == src.time_ns)
            .unwrap();
        assert!(mm_back.depth.bits_eq(&src.depth));
        let m_back = c
            .frames
            .iter()
            .find(|f| f.topic == write::TOPIC_DEPTH_M && f.time_ns == src.time_ns)
            .unwrap();
        assert!(m_back.depth.bits_eq(&Depth::Float32M(write::mm_to_m(mm))));
        assert_eq!(m_back.invalid_fraction(), src.invalid_fraction());
    }
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn rosbag2_directory_output_has_metadata() {
    let dir = tmp_dir("bagdir").join("flight");
    let mut rec = McapRecorder::create_bag_dir(&dir).unwrap();
    for i in 0..3u64 {
        let d = Depth::Mono16Mm(vec![1000 + i as u16; 12]);
        rec.write_depth("/d", T0 + i * DT, 0, "cam", 4, 3, &d)
            .unwrap();
    }
    rec.finish().unwrap();
    let meta = std::fs::read_to_string(dir.join("metadata.yaml")).unwrap();
    for want in [
        "storage_identifier: mcap",
        "message_count: 3",
        "nanoseconds: 200000000",
        "nanoseconds_since_epoch: 1700000000000000000",
        "name: \"/d\"",
        "type: sensor_msgs/msg/Image",
        "- flight_0.mcap",
    ] {
        assert!(meta.contains(want), "{want} missing in\n{meta}");
    }
    let c = Recording::open(&dir).unwrap().read_all(false).unwrap();
    assert_eq!(c.frames.len(), 3);
    assert_eq!(c.frames[2].depth, Depth::Mono16Mm(vec![1002; 12]));
    let _ = std::fs::remove_dir_all(dir.parent().unwrap());
}
