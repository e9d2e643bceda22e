//! Depth frames stored as 16-bit TIFFs, as PCL's image grabber writes them
//! (`frame_YYYYMMDDTHHMMSS.ffffff_depth.tiff`, millimetres, 0 = invalid) with the
//! intrinsics in an `intrinsics.xml` (`<depth><focal_length_x>…`).
//!
//! The project's real-camera test frames (`tests/data/pcl/`, BSD-3-Clause, from the Point Cloud
//! Library's test suite) are in this form: 640x480 from an OpenNI structured-light camera, fx = fy = 525,
//! cx = 320, cy = 240.

use std::path::{Path, PathBuf};

use super::msgs::{CameraInfoMsg, Depth};
use super::wire::Header;
use super::{RecordedFrame, RecordingError};

/// Reads one 16-bit single-channel TIFF as a `16UC1` millimetre frame. `time_ns` and the
/// topic are taken from the file name (see [`time_from_pcl_name`]); 0 and the file stem when
/// the name does not follow PCL's pattern.
pub fn read_depth_tiff(path: impl AsRef<Path>) -> Result<RecordedFrame, RecordingError> {
    let path = path.as_ref();
    let err = |why: String| RecordingError::Tiff {
        path: path.to_path_buf(),
        why,
    };
    let file = std::fs::File::open(path).map_err(|source| RecordingError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut dec = tiff::decoder::Decoder::new(std::io::BufReader::new(file))
        .map_err(|e| err(format!("not a TIFF: {e}")))?;
    let color = dec.colortype().map_err(|e| err(e.to_string()))?;
    if color != tiff::ColorType::Gray(16) {
        return Err(err(format!(
            "colour type {color:?}; a depth TIFF is 16-bit grey (millimetres)"
        )));
    }
    let (width, height) = dec.dimensions().map_err(|e| err(e.to_string()))?;
    let depth = match dec.read_image().map_err(|e| err(e.to_string()))? {
        tiff::decoder::DecodingResult::U16(v) => v,
        _ => return Err(err("decoded to a sample type other than u16".into())),
    };
    if depth.len() != width as usize * height as usize {
        return Err(err(format!("{} samples for {width}x{height}", depth.len())));
    }
    let name = path
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or_default();
    let time_ns = time_from_pcl_name(name).unwrap_or(0);
    Ok(RecordedFrame {
        time_ns,
        stamp_ns: time_ns as i64,
        topic: path
            .file_stem()
            .and_then(|n| n.to_str())
            .unwrap_or_default()
            .to_owned(),
        frame_id: "camera_depth_optical_frame".into(),
        width,
        height,
        depth: Depth::Mono16Mm(depth),
    })
}

/// `*_depth.tiff` files of a directory in name (= time) order.
pub fn depth_tiffs_in(dir: impl AsRef<Path>) -> Result<Vec<PathBuf>, RecordingError> {
    let dir = dir.as_ref();
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|source| RecordingError::Io {
            path: dir.to_path_buf(),
            source,
        })?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.ends_with("_depth.tiff") || n.ends_with("_depth.tif"))
        })
        .collect();
    v.sort();
    Ok(v)
}

/// Parses PCL's `frame_20121214T142255.814212_depth.tiff` into ns since the Unix epoch (UTC).
pub fn time_from_pcl_name(name: &str) -> Option<u64> {
    let rest = name.strip_prefix("frame_")?;
    let (date, rest) = rest.split_once('T')?;
    let (clock, rest) = rest.split_once('.')?;
    let micros: String = rest.chars().take_while(|c| c.is_ascii_digit()).collect();
    if date.len() != 8 || clock.len() != 6 || micros.is_empty() || micros.len() > 9 {
        return None;
    }
    let num = |s: &str| s.parse::<i64>().ok();
    let (y, mo, d) = (num(&date[..4])?, num(&date[4..6])?, num(&date[6..])?);
    let (h, mi, s) = (num(&clock[..2])?, num(&clock[2..4])?, num(&clock[4..])?);
    if !(1..=12).contains(&mo) || !(1..=31).contains(&d) || h > 23 || mi > 59 || s > 60 {
        return None;
    }
    let frac = num(&micros)? * 10i64.pow(9 - micros.len() as u32);
    let secs = days_from_civil(y, mo, d) * 86_400 + h * 3600 + mi * 60 + s;
    u64::try_from(secs * 1_000_000_000 + frac).ok()
}

/// Days since 1970-01-01 of a proleptic Gregorian date (Howard Hinnant's algorithm).
fn days_from_civil(y: i64, m: i64, d: i64) -> i64 {
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let mp = (m + 9) % 12;
    let doy = (153 * mp + 2) / 5 + d - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146_097 + doe - 719_468
}

/// Depth-camera intrinsics of a PCL `intrinsics.xml`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PclIntrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// Metres per depth unit (0.001 for millimetres).
    pub z_factor: f64,
}

impl PclIntrinsics {
    /// Reads the `<depth>` block of `intrinsics.xml` (the file is flat: no attributes, no
    /// nesting inside the block, so a tag scan is enough).
    pub fn read(path: impl AsRef<Path>) -> Result<Self, RecordingError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| RecordingError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text).map_err(|why| RecordingError::Tiff {
            path: path.to_path_buf(),
            why,
        })
    }

    /// Parses the text of `intrinsics.xml`.
    pub fn parse(text: &str) -> Result<Self, String> {
        let block =
            between(text, "<depth>", "</depth>").ok_or_else(|| "no <depth> block".to_owned())?;
        let field = |tag: &str| -> Result<f64, String> {
            let open = format!("<{tag}>");
            let close = format!("</{tag}>");
            between(block, &open, &close)
                .ok_or_else(|| format!("no <{tag}> in <depth>"))?
                .trim()
                .parse::<f64>()
                .map_err(|e| format!("<{tag}>: {e}"))
        };
        Ok(PclIntrinsics {
            fx: field("focal_length_x")?,
            fy: field("focal_length_y")?,
            cx: field("principal_point_x")?,
            cy: field("principal_point_y")?,
            z_factor: field("z_multiplication_factor").unwrap_or(0.001),
        })
    }

    /// As a `CameraInfo` (no distortion) for a `width` x `height` frame.
    pub fn camera_info(&self, width: u32, height: u32) -> CameraInfoMsg {
        CameraInfoMsg {
            header: Header {
                stamp_ns: 0,
                frame_id: "camera_depth_optical_frame".into(),
            },
            width,
            height,
            distortion_model: "plumb_bob".into(),
            d: vec![0.0; 5],
            k: [self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0],
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [
                self.fx, 0.0, self.cx, 0.0, 0.0, self.fy, self.cy, 0.0, 0.0, 0.0, 1.0, 0.0,
            ],
        }
    }
}

fn between<'a>(s: &'a str, open: &str, close: &str) -> Option<&'a str> {
    let start = s.find(open)? + open.len();
    let len = s.get(start..)?.find(close)?;
    s.get(start..start + len)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pcl_file_names_to_time() {
        // 2012-12-14 14:22:55.814212 UTC = 1355494975.814212 s.
        assert_eq!(
            time_from_pcl_name("frame_20121214T142255.814212_depth.tiff"),
            Some(1_355_494_975_814_212_000)
        );
        assert_eq!(days_from_civil(1970, 1, 1), 0);
        assert_eq!(days_from_civil(2000, 3, 1), 11_017);
        assert_eq!(time_from_pcl_name("depth.tiff"), None);
        assert_eq!(time_from_pcl_name("frame_2012T1.x"), None);
    }

    #[test]
    fn intrinsics_parse() {
        let x = "<rgb><focal_length_x>1</focal_length_x></rgb><depth>\n\
                 <focal_length_x>525</focal_length_x><focal_length_y>524.5</focal_length_y>\
                 <principal_point_x>320</principal_point_x><principal_point_y>240</principal_point_y>\
                 </depth>";
        let i = PclIntrinsics::parse(x).unwrap();
        assert_eq!(
            (i.fx, i.fy, i.cx, i.cy, i.z_factor),
            (525.0, 524.5, 320.0, 240.0, 0.001)
        );
        assert!(PclIntrinsics::parse("<depth></depth>").is_err());
    }
}
