//! The three message types a depth replay needs, decoded from either wire format, and their
//! ROS 2 CDR encoding and `ros2msg` schema text for writing.
//!
//! * `sensor_msgs/Image` with a depth encoding (REP 118): `16UC1` millimetres (0 = invalid)
//!   or `32FC1` metres along the camera optical axis (NaN invalid, -Inf too close, +Inf no
//!   return). Rows are `step` bytes apart (`step >= width * bpp`; always index by `step`), and
//!   pixel byte order follows `is_bigendian`, not the CDR header.
//! * `nav_msgs/Odometry`: pose in `header.frame_id`, twist in `child_frame_id`.
//! * `sensor_msgs/CameraInfo`: intrinsics `K` (row-major 3x3), distortion `D`.

use super::cdr::CdrWriter;
use super::wire::{DecodeError, Header, WireReader};

/// Depth pixels of a frame, tightly packed row-major (`width * height` values, row 0 = top).
#[derive(Debug, Clone, PartialEq)]
pub enum Depth {
    /// `16UC1`: millimetres, 0 = invalid.
    Mono16Mm(Vec<u16>),
    /// `32FC1`: metres; NaN / ±Inf are invalid (REP 117).
    Float32M(Vec<f32>),
}

impl Depth {
    /// ROS encoding string.
    pub fn encoding(&self) -> &'static str {
        match self {
            Depth::Mono16Mm(_) => "16UC1",
            Depth::Float32M(_) => "32FC1",
        }
    }

    /// Number of pixels.
    pub fn len(&self) -> usize {
        match self {
            Depth::Mono16Mm(v) => v.len(),
            Depth::Float32M(v) => v.len(),
        }
    }

    /// Whether there are no pixels.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Depth of pixel `i` in metres, `None` if invalid (0 mm, NaN, ±Inf, negative).
    pub fn metres(&self, i: usize) -> Option<f32> {
        let m = match self {
            Depth::Mono16Mm(v) => match *v.get(i)? {
                0 => return None,
                mm => f32::from(mm) / 1000.0,
            },
            Depth::Float32M(v) => *v.get(i)?,
        };
        (m.is_finite() && m > 0.0).then_some(m)
    }

    /// Bitwise equality (NaN payloads included): what "read back identical" means.
    pub fn bits_eq(&self, other: &Depth) -> bool {
        match (self, other) {
            (Depth::Mono16Mm(a), Depth::Mono16Mm(b)) => a == b,
            (Depth::Float32M(a), Depth::Float32M(b)) => {
                a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
            }
            _ => false,
        }
    }

    /// Little-endian pixel bytes, `width * bpp` per row (no padding).
    pub fn to_le_bytes(&self) -> Vec<u8> {
        match self {
            Depth::Mono16Mm(v) => v.iter().flat_map(|x| x.to_le_bytes()).collect(),
            Depth::Float32M(v) => v.iter().flat_map(|x| x.to_le_bytes()).collect(),
        }
    }
}

/// A decoded `sensor_msgs/Image`: either depth or an image kind that replay skips.
#[derive(Debug, Clone, PartialEq)]
pub enum ImageMsg {
    /// A depth image.
    Depth {
        header: Header,
        width: u32,
        height: u32,
        depth: Depth,
    },
    /// An image whose encoding is not a depth encoding (e.g. `rgb8`).
    NotDepth { encoding: String },
}

/// Bytes per pixel of the supported depth encodings.
fn depth_bpp(encoding: &str) -> Option<usize> {
    match encoding {
        "16UC1" => Some(2),
        "32FC1" => Some(4),
        _ => None,
    }
}

/// Decodes `sensor_msgs/Image`.
pub fn decode_image<'a, R: WireReader<'a>>(r: &mut R) -> Result<ImageMsg, DecodeError> {
    let header = r.header()?;
    let height = r.u32()?;
    let width = r.u32()?;
    let encoding = r.string()?;
    let is_bigendian = r.u8()?;
    let step = r.u32()? as usize;
    let data = r.byte_seq()?;
    let Some(bpp) = depth_bpp(encoding) else {
        return Ok(ImageMsg::NotDepth {
            encoding: encoding.to_owned(),
        });
    };
    let (w, h) = (width as usize, height as usize);
    let row = w
        .checked_mul(bpp)
        .ok_or_else(|| DecodeError::Invalid(format!("width {width} overflows")))?;
    if step < row {
        return Err(DecodeError::Invalid(format!(
            "step {step} < width {width} * {bpp} bytes"
        )));
    }
    // The last row may omit its padding; everything before it is `step` apart.
    let need = match h {
        0 => 0,
        _ => step
            .checked_mul(h - 1)
            .and_then(|n| n.checked_add(row))
            .ok_or_else(|| DecodeError::Invalid(format!("{height} rows of {step} overflow")))?,
    };
    if data.len() < need {
        return Err(DecodeError::Invalid(format!(
            "data has {} bytes, {width}x{height} {encoding} with step {step} needs {need}",
            data.len()
        )));
    }
    let big = is_bigendian != 0;
    let rows = (0..h).filter_map(|y| data.get(y * step..y * step + row));
    let depth = if bpp == 2 {
        let mut v = Vec::with_capacity(w * h);
        for line in rows {
            v.extend(line.chunks_exact(2).map(|p| {
                let b = [p[0], p[1]];
                if big {
                    u16::from_be_bytes(b)
                } else {
                    u16::from_le_bytes(b)
                }
            }));
        }
        Depth::Mono16Mm(v)
    } else {
        let mut v = Vec::with_capacity(w * h);
        for line in rows {
            v.extend(line.chunks_exact(4).map(|p| {
                let b = [p[0], p[1], p[2], p[3]];
                if big {
                    f32::from_be_bytes(b)
                } else {
                    f32::from_le_bytes(b)
                }
            }));
        }
        Depth::Float32M(v)
    };
    Ok(ImageMsg::Depth {
        header,
        width,
        height,
        depth,
    })
}

/// A decoded `nav_msgs/Odometry` (covariances dropped).
#[derive(Debug, Clone, PartialEq)]
pub struct OdometryMsg {
    pub header: Header,
    pub child_frame_id: String,
    /// Position of `child_frame_id` in `header.frame_id`, metres.
    pub position: [f64; 3],
    /// Orientation quaternion `(x, y, z, w)`, `header.frame_id` <- `child_frame_id`.
    pub orientation: [f64; 4],
    /// Linear velocity in `child_frame_id`, m/s.
    pub linear: [f64; 3],
    /// Angular velocity in `child_frame_id`, rad/s.
    pub angular: [f64; 3],
}

/// Decodes `nav_msgs/Odometry`.
pub fn decode_odometry<'a, R: WireReader<'a>>(r: &mut R) -> Result<OdometryMsg, DecodeError> {
    let header = r.header()?;
    let child_frame_id = r.string()?.to_owned();
    let position = r.f64_array::<3>()?;
    let orientation = r.f64_array::<4>()?;
    let _pose_cov = r.f64_array::<36>()?;
    let linear = r.f64_array::<3>()?;
    let angular = r.f64_array::<3>()?;
    let _twist_cov = r.f64_array::<36>()?;
    Ok(OdometryMsg {
        header,
        child_frame_id,
        position,
        orientation,
        linear,
        angular,
    })
}

/// A decoded `sensor_msgs/CameraInfo` (binning and ROI dropped).
#[derive(Debug, Clone, PartialEq)]
pub struct CameraInfoMsg {
    pub header: Header,
    pub width: u32,
    pub height: u32,
    pub distortion_model: String,
    /// Distortion coefficients (`plumb_bob`: k1, k2, t1, t2, k3).
    pub d: Vec<f64>,
    /// Intrinsics, row-major `[fx 0 cx; 0 fy cy; 0 0 1]`, pixels.
    pub k: [f64; 9],
    /// Rectification rotation, row-major.
    pub r: [f64; 9],
    /// Projection, row-major 3x4.
    pub p: [f64; 12],
}

/// Decodes `sensor_msgs/CameraInfo`.
pub fn decode_camera_info<'a, R: WireReader<'a>>(r: &mut R) -> Result<CameraInfoMsg, DecodeError> {
    let header = r.header()?;
    let height = r.u32()?;
    let width = r.u32()?;
    let distortion_model = r.string()?.to_owned();
    let d = r.f64_seq()?;
    let k = r.f64_array::<9>()?;
    let rot = r.f64_array::<9>()?;
    let p = r.f64_array::<12>()?;
    // binning_x, binning_y, roi {x_offset, y_offset, height, width, do_rectify}.
    for _ in 0..6 {
        r.u32()?;
    }
    r.u8()?;
    Ok(CameraInfoMsg {
        header,
        width,
        height,
        distortion_model,
        d,
        k,
        r: rot,
        p,
    })
}

/// CDR (LE) of a depth `sensor_msgs/msg/Image`, `step = width * bpp`, little-endian pixels.
pub fn encode_image_cdr(
    stamp_ns: i64,
    frame_id: &str,
    width: u32,
    height: u32,
    depth: &Depth,
) -> Vec<u8> {
    let data = depth.to_le_bytes();
    let bpp = match depth {
        Depth::Mono16Mm(_) => 2,
        Depth::Float32M(_) => 4,
    };
    let mut w = CdrWriter::with_capacity(data.len() + 64 + frame_id.len());
    w.header(stamp_ns, frame_id);
    w.u32(height);
    w.u32(width);
    w.string(depth.encoding());
    w.u8(0);
    w.u32(width * bpp);
    w.byte_seq(&data);
    w.finish()
}

/// CDR (LE) of `nav_msgs/msg/Odometry` with zero covariances.
pub fn encode_odometry_cdr(m: &OdometryMsg) -> Vec<u8> {
    let mut w = CdrWriter::with_capacity(720);
    w.header(m.header.stamp_ns, &m.header.frame_id);
    w.string(&m.child_frame_id);
    w.f64_array(&m.position);
    w.f64_array(&m.orientation);
    w.f64_array(&[0.0; 36]);
    w.f64_array(&m.linear);
    w.f64_array(&m.angular);
    w.f64_array(&[0.0; 36]);
    w.finish()
}

/// CDR (LE) of `sensor_msgs/msg/CameraInfo` (no binning, empty ROI).
pub fn encode_camera_info_cdr(m: &CameraInfoMsg) -> Vec<u8> {
    let mut w = CdrWriter::with_capacity(400);
    w.header(m.header.stamp_ns, &m.header.frame_id);
    w.u32(m.height);
    w.u32(m.width);
    w.string(&m.distortion_model);
    w.f64_seq(&m.d);
    w.f64_array(&m.k);
    w.f64_array(&m.r);
    w.f64_array(&m.p);
    for _ in 0..6 {
        w.u32(0);
    }
    w.u8(0);
    w.finish()
}

const SEP: &str =
    "================================================================================\n";

/// `ros2msg` schema text of `sensor_msgs/msg/Image` in the concatenated form rosbag2 writes
/// (top-level definition, then each dependency after a separator line and `MSG: type`).
pub fn image_schema() -> String {
    format!(
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\n\
         uint8 is_bigendian\nuint32 step\nuint8[] data\n{}",
        header_deps()
    )
}

/// `ros2msg` schema text of `nav_msgs/msg/Odometry`.
pub fn odometry_schema() -> String {
    let mut s = String::from(
        "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\n\
         geometry_msgs/TwistWithCovariance twist\n",
    );
    s += &header_deps();
    for (name, body) in [
        (
            "geometry_msgs/PoseWithCovariance",
            "geometry_msgs/Pose pose\nfloat64[36] covariance\n",
        ),
        (
            "geometry_msgs/Pose",
            "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n",
        ),
        ("geometry_msgs/Point", "float64 x\nfloat64 y\nfloat64 z\n"),
        (
            "geometry_msgs/Quaternion",
            "float64 x\nfloat64 y\nfloat64 z\nfloat64 w\n",
        ),
        (
            "geometry_msgs/TwistWithCovariance",
            "geometry_msgs/Twist twist\nfloat64[36] covariance\n",
        ),
        (
            "geometry_msgs/Twist",
            "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n",
        ),
        ("geometry_msgs/Vector3", "float64 x\nfloat64 y\nfloat64 z\n"),
    ] {
        s += &format!("{SEP}MSG: {name}\n{body}");
    }
    s
}

/// `ros2msg` schema text of `sensor_msgs/msg/CameraInfo`.
pub fn camera_info_schema() -> String {
    format!(
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\n\
         float64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\n\
         uint32 binning_y\nsensor_msgs/RegionOfInterest roi\n{}{SEP}MSG: sensor_msgs/RegionOfInterest\n\
         uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n",
        header_deps()
    )
}

fn header_deps() -> String {
    format!(
        "{SEP}MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n\
         {SEP}MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
    )
}

#[cfg(test)]
mod tests {
    use super::super::cdr::CdrReader;
    use super::*;

    #[test]
    fn image_roundtrip_and_step_padding() {
        let depth = Depth::Mono16Mm((0..12).map(|i| 500 + i).collect());
        let b = encode_image_cdr(5, "cam", 4, 3, &depth);
        let m = decode_image(&mut CdrReader::new(&b).unwrap()).unwrap();
        assert_eq!(
            m,
            ImageMsg::Depth {
                header: Header {
                    stamp_ns: 5,
                    frame_id: "cam".into()
                },
                width: 4,
                height: 3,
                depth: depth.clone()
            }
        );
    }

    #[test]
    fn image_rejects_short_step_and_short_data() {
        let mut w = CdrWriter::new();
        w.header(0, "");
        w.u32(2);
        w.u32(4);
        w.string("16UC1");
        w.u8(0);
        w.u32(6); // < 4 * 2
        w.byte_seq(&[0; 12]);
        let b = w.finish();
        assert!(matches!(
            decode_image(&mut CdrReader::new(&b).unwrap()),
            Err(DecodeError::Invalid(_))
        ));
        let mut w = CdrWriter::new();
        w.header(0, "");
        w.u32(2);
        w.u32(4);
        w.string("32FC1");
        w.u8(0);
        w.u32(16);
        w.byte_seq(&[0; 20]); // needs 32
        let b = w.finish();
        assert!(matches!(
            decode_image(&mut CdrReader::new(&b).unwrap()),
            Err(DecodeError::Invalid(_))
        ));
    }

    #[test]
    fn metres_marks_invalid() {
        let d = Depth::Mono16Mm(vec![0, 1500]);
        assert_eq!(d.metres(0), None);
        assert_eq!(d.metres(1), Some(1.5));
        assert_eq!(d.metres(2), None);
        let f = Depth::Float32M(vec![f32::NAN, f32::INFINITY, f32::NEG_INFINITY, 2.0]);
        assert_eq!(
            (0..4).map(|i| f.metres(i)).collect::<Vec<_>>(),
            vec![None, None, None, Some(2.0)]
        );
    }

    #[test]
    fn odometry_and_camera_info_roundtrip() {
        let o = OdometryMsg {
            header: Header {
                stamp_ns: 1_000_000_007,
                frame_id: "odom".into(),
            },
            child_frame_id: "base_link".into(),
            position: [1.0, 2.0, 3.0],
            orientation: [0.0, 0.0, 0.0, 1.0],
            linear: [0.5, 0.25, -0.125],
            angular: [0.01, 0.02, 0.03],
        };
        let b = encode_odometry_cdr(&o);
        assert_eq!(
            decode_odometry(&mut CdrReader::new(&b).unwrap()).unwrap(),
            o
        );
        let c = CameraInfoMsg {
            header: o.header.clone(),
            width: 160,
            height: 90,
            distortion_model: "plumb_bob".into(),
            d: vec![0.0; 5],
            k: [80.0, 0.0, 80.0, 0.0, 80.0, 45.0, 0.0, 0.0, 1.0],
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [
                80.0, 0.0, 80.0, 0.0, 0.0, 80.0, 45.0, 0.0, 0.0, 0.0, 1.0, 0.0,
            ],
        };
        let b = encode_camera_info_cdr(&c);
        let mut r = CdrReader::new(&b).unwrap();
        assert_eq!(decode_camera_info(&mut r).unwrap(), c);
        assert_eq!(r.remaining(), 0);
    }
}
