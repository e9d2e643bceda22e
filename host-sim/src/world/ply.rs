//! Reading PLY files (the Stanford polygon format upstream's maps are stored in): ASCII,
//! binary little-endian and binary big-endian, any elements and properties, of which the
//! vertices' `x`, `y`, `z` (metres) and the faces' vertex index lists are kept.
//!
//! Every malformed file is answered with a [`PlyError`] that says what is wrong and where,
//! never a panic; sizes are checked against the bytes actually present before anything is
//! allocated.

use glam::Vec3;

/// A PLY file's geometry.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Ply {
    /// Vertex positions (m).
    pub points: Vec<Vec3>,
    /// Faces as vertex index lists (polygons as given; empty for a point cloud).
    pub faces: Vec<Vec<u32>>,
}

/// Why a PLY file was refused.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum PlyError {
    /// The file does not start with the `ply` magic line.
    NotPly,
    /// The header has no `end_header` line.
    NoEndHeader,
    /// A header line could not be understood.
    BadHeader {
        /// 1-based line number.
        line: usize,
        /// What was wrong.
        what: String,
    },
    /// The vertex element lacks an `x`, `y` or `z` property.
    MissingCoordinate(&'static str),
    /// The body ends before every declared element was read.
    Truncated {
        /// Element being read.
        element: String,
        /// Index of the item that is incomplete.
        index: u64,
    },
    /// An ASCII value is not a number of its property's type.
    BadValue {
        /// Element being read.
        element: String,
        /// Index of the item.
        index: u64,
        /// The text found.
        text: String,
    },
    /// A face refers to a vertex that does not exist.
    BadIndex {
        /// Face index.
        face: u64,
        /// The vertex index found.
        vertex: i64,
    },
    /// A coordinate is NaN or infinite.
    NonFinite {
        /// Vertex index.
        vertex: u64,
    },
}

impl std::fmt::Display for PlyError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PlyError::NotPly => write!(f, "not a PLY file (the first line must be `ply`)"),
            PlyError::NoEndHeader => write!(f, "the PLY header has no `end_header` line"),
            PlyError::BadHeader { line, what } => write!(f, "PLY header line {line}: {what}"),
            PlyError::MissingCoordinate(c) => {
                write!(f, "the PLY vertex element has no `{c}` property")
            }
            PlyError::Truncated { element, index } => {
                write!(f, "the PLY file ends inside {element} {index}")
            }
            PlyError::BadValue {
                element,
                index,
                text,
            } => write!(
                f,
                "PLY {element} {index}: {text:?} is not a number of its type"
            ),
            PlyError::BadIndex { face, vertex } => {
                write!(
                    f,
                    "PLY face {face} refers to vertex {vertex}, which does not exist"
                )
            }
            PlyError::NonFinite { vertex } => {
                write!(f, "PLY vertex {vertex} has a NaN or infinite coordinate")
            }
        }
    }
}

impl std::error::Error for PlyError {}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Format {
    Ascii,
    Little,
    Big,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(s: &str) -> Option<Scalar> {
        Some(match s {
            "char" | "int8" => Scalar::I8,
            "uchar" | "uint8" => Scalar::U8,
            "short" | "int16" => Scalar::I16,
            "ushort" | "uint16" => Scalar::U16,
            "int" | "int32" => Scalar::I32,
            "uint" | "uint32" => Scalar::U32,
            "float" | "float32" => Scalar::F32,
            "double" | "float64" => Scalar::F64,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }

    fn is_int(self) -> bool {
        !matches!(self, Scalar::F32 | Scalar::F64)
    }
}

#[derive(Clone, Debug)]
enum Property {
    Scalar(String, Scalar),
    List(String, Scalar, Scalar),
}

#[derive(Clone, Debug)]
struct Element {
    name: String,
    count: u64,
    properties: Vec<Property>,
}

/// Reads the values of one body, in ASCII or binary.
struct Body<'a> {
    format: Format,
    bytes: &'a [u8],
    at: usize,
}

impl Body<'_> {
    /// The next value of type `t`, or `None` at the end of the data.
    fn value(&mut self, t: Scalar) -> Option<Result<f64, String>> {
        if self.format == Format::Ascii {
            let rest = &self.bytes[self.at..];
            let start = rest.iter().position(|b| !b.is_ascii_whitespace())?;
            let len = rest[start..]
                .iter()
                .position(|b| b.is_ascii_whitespace())
                .unwrap_or(rest.len() - start);
            self.at += start + len;
            let text = String::from_utf8_lossy(&rest[start..start + len]).to_string();
            let v = if t.is_int() {
                text.parse::<i64>().map(|v| v as f64).ok()
            } else {
                text.parse::<f64>().ok()
            };
            return Some(v.ok_or(text));
        }
        let n = t.size();
        let raw = self.bytes.get(self.at..self.at + n)?;
        self.at += n;
        let mut b = [0u8; 8];
        b[..n].copy_from_slice(raw);
        if self.format == Format::Big {
            b[..n].reverse();
        }
        Some(Ok(match t {
            Scalar::I8 => f64::from(b[0] as i8),
            Scalar::U8 => f64::from(b[0]),
            Scalar::I16 => f64::from(i16::from_le_bytes([b[0], b[1]])),
            Scalar::U16 => f64::from(u16::from_le_bytes([b[0], b[1]])),
            Scalar::I32 => f64::from(i32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            Scalar::U32 => f64::from(u32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            Scalar::F32 => f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            Scalar::F64 => f64::from_le_bytes(b),
        }))
    }
}

/// Parses a PLY file.
pub fn parse(bytes: &[u8]) -> Result<Ply, PlyError> {
    // Header: lines up to and including `end_header`.
    let end = find_end_header(bytes).ok_or(if bytes.starts_with(b"ply") {
        PlyError::NoEndHeader
    } else {
        PlyError::NotPly
    })?;
    let header = String::from_utf8_lossy(&bytes[..end.0]);
    let mut lines = header.lines().enumerate();
    match lines.next() {
        Some((_, l)) if l.trim() == "ply" => {}
        _ => return Err(PlyError::NotPly),
    }
    let bad = |line: usize, what: &str| PlyError::BadHeader {
        line: line + 1,
        what: what.to_string(),
    };
    let mut format = None;
    let mut elements: Vec<Element> = Vec::new();
    for (i, line) in lines {
        let words: Vec<&str> = line.split_whitespace().collect();
        match words.as_slice() {
            [] => {}
            ["comment", ..] | ["obj_info", ..] | ["end_header"] => {}
            ["format", f, "1.0"] => {
                format = Some(match *f {
                    "ascii" => Format::Ascii,
                    "binary_little_endian" => Format::Little,
                    "binary_big_endian" => Format::Big,
                    _ => return Err(bad(i, &format!("unknown format {f:?}"))),
                })
            }
            ["element", name, count] => elements.push(Element {
                name: (*name).to_string(),
                count: count
                    .parse()
                    .map_err(|_| bad(i, &format!("element count {count:?}")))?,
                properties: Vec::new(),
            }),
            ["property", "list", n, t, name] => {
                let (n, t) = (Scalar::parse(n), Scalar::parse(t));
                let (Some(n), Some(t)) = (n, t) else {
                    return Err(bad(i, "unknown list property type"));
                };
                if !n.is_int() {
                    return Err(bad(i, "a list's length must be an integer type"));
                }
                elements
                    .last_mut()
                    .ok_or_else(|| bad(i, "property before any element"))?
                    .properties
                    .push(Property::List((*name).to_string(), n, t));
            }
            ["property", t, name] => {
                let t = Scalar::parse(t).ok_or_else(|| bad(i, &format!("unknown type {t:?}")))?;
                elements
                    .last_mut()
                    .ok_or_else(|| bad(i, "property before any element"))?
                    .properties
                    .push(Property::Scalar((*name).to_string(), t));
            }
            _ => return Err(bad(i, &format!("cannot read {line:?}"))),
        }
    }
    let format = format.ok_or_else(|| bad(1, "no `format` line"))?;
    let mut body = Body {
        format,
        bytes,
        at: end.1,
    };
    let mut ply = Ply::default();
    for e in &elements {
        let is_vertex = e.name == "vertex";
        let is_face = e.name == "face";
        let coord = |c: &'static str| {
            e.properties
                .iter()
                .position(|p| matches!(p, Property::Scalar(n, _) if n == c))
                .ok_or(PlyError::MissingCoordinate(c))
        };
        let xyz = if is_vertex {
            Some([coord("x")?, coord("y")?, coord("z")?])
        } else {
            None
        };
        // Every item needs at least one byte (or one ASCII character): no count may claim
        // more items than there are bytes left.
        let left = (bytes.len() - body.at) as u64;
        if e.count > left.saturating_add(1) && !e.properties.is_empty() {
            return Err(PlyError::Truncated {
                element: e.name.clone(),
                index: left,
            });
        }
        let truncated = |index| PlyError::Truncated {
            element: e.name.clone(),
            index,
        };
        for index in 0..e.count {
            let mut p = [0.0f64; 3];
            for (k, prop) in e.properties.iter().enumerate() {
                let mut read = |t: Scalar| -> Result<f64, PlyError> {
                    match body.value(t) {
                        None => Err(truncated(index)),
                        Some(Err(text)) => Err(PlyError::BadValue {
                            element: e.name.clone(),
                            index,
                            text,
                        }),
                        Some(Ok(v)) => Ok(v),
                    }
                };
                match prop {
                    Property::Scalar(_, t) => {
                        let v = read(*t)?;
                        if let Some(j) = xyz.and_then(|c| c.iter().position(|&c| c == k)) {
                            p[j] = v;
                        }
                    }
                    Property::List(name, n, t) => {
                        let len = read(*n)?;
                        if !(0.0..=1_000_000.0).contains(&len) {
                            return Err(PlyError::BadValue {
                                element: e.name.clone(),
                                index,
                                text: format!("list length {len}"),
                            });
                        }
                        let mut list = Vec::with_capacity((len as usize).min(64));
                        for _ in 0..len as usize {
                            list.push(read(*t)?);
                        }
                        if is_face && (name == "vertex_indices" || name == "vertex_index") {
                            let mut face = Vec::with_capacity(list.len());
                            for v in list {
                                if v < 0.0 || v >= ply.points.len() as f64 {
                                    return Err(PlyError::BadIndex {
                                        face: index,
                                        vertex: v as i64,
                                    });
                                }
                                face.push(v as u32);
                            }
                            ply.faces.push(face);
                        }
                    }
                }
            }
            if is_vertex {
                let v = Vec3::new(p[0] as f32, p[1] as f32, p[2] as f32);
                if !v.is_finite() {
                    return Err(PlyError::NonFinite { vertex: index });
                }
                ply.points.push(v);
            }
        }
    }
    Ok(ply)
}

/// Byte ranges of the header (up to the end of `end_header`'s line) and the start of the body.
fn find_end_header(bytes: &[u8]) -> Option<(usize, usize)> {
    let key = b"end_header";
    let mut line_start = 0;
    for (i, &b) in bytes.iter().enumerate() {
        if b == b'\n' {
            let line = &bytes[line_start..i];
            let line = line.strip_suffix(b"\r").unwrap_or(line);
            if line.trim_ascii() == key {
                return Some((i, i + 1));
            }
            line_start = i + 1;
        }
    }
    None
}

/// Reads a PLY file from disk.
pub fn load(path: &std::path::Path) -> anyhow::Result<Ply> {
    let bytes =
        std::fs::read(path).map_err(|e| anyhow::anyhow!("reading {}: {e}", path.display()))?;
    parse(&bytes).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    const ASCII: &str = "ply\nformat ascii 1.0\ncomment a tetrahedron\nelement vertex 4\n\
        property float x\nproperty float y\nproperty float z\nproperty uchar red\n\
        element face 2\nproperty list uchar int vertex_indices\nend_header\n\
        0 0 0 255\n1 0 0 0\n0 1 0 0\n0 0 1.5 7\n3 0 1 2\n3 0 1 3\n";

    fn binary(big: bool) -> Vec<u8> {
        let mut b = format!(
            "ply\nformat binary_{}_endian 1.0\nelement vertex 4\nproperty double x\n\
             property float y\nproperty float z\nproperty uchar red\nelement face 2\n\
             property list uchar int vertex_indices\nend_header\n",
            if big { "big" } else { "little" }
        )
        .into_bytes();
        let pts = [
            [0.0f32, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 1.5],
        ];
        for (i, p) in pts.iter().enumerate() {
            let x = f64::from(p[0]);
            b.extend(if big {
                x.to_be_bytes()
            } else {
                x.to_le_bytes()
            });
            for v in &p[1..] {
                b.extend(if big {
                    v.to_be_bytes()
                } else {
                    v.to_le_bytes()
                });
            }
            b.push(i as u8);
        }
        for face in [[0i32, 1, 2], [0, 1, 3]] {
            b.push(3);
            for v in face {
                b.extend(if big {
                    v.to_be_bytes()
                } else {
                    v.to_le_bytes()
                });
            }
        }
        b
    }

    #[test]
    fn ascii_and_binary_read_the_same_geometry() {
        let a = parse(ASCII.as_bytes()).unwrap();
        assert_eq!(a.points.len(), 4);
        assert_eq!(a.points[3], Vec3::new(0.0, 0.0, 1.5));
        assert_eq!(a.faces, vec![vec![0, 1, 2], vec![0, 1, 3]]);
        assert_eq!(parse(&binary(false)).unwrap(), a);
        assert_eq!(parse(&binary(true)).unwrap(), a);
    }

    #[test]
    fn malformed_files_get_clear_errors() {
        assert_eq!(parse(b"solid cube\n"), Err(PlyError::NotPly));
        assert_eq!(
            parse(b"ply\nformat ascii 1.0\n"),
            Err(PlyError::NoEndHeader)
        );
        let no_z = ASCII.replace("property float z\n", "");
        assert_eq!(
            parse(no_z.as_bytes()),
            Err(PlyError::MissingCoordinate("z"))
        );
        let bad_type = ASCII.replace("property float y", "property quad y");
        assert!(matches!(
            parse(bad_type.as_bytes()),
            Err(PlyError::BadHeader { line: 6, .. })
        ));
        let bad_value = ASCII.replace("1 0 0 0\n", "1 zero 0 0\n");
        let e = parse(bad_value.as_bytes()).unwrap_err();
        assert!(e.to_string().contains("\"zero\""), "{e}");
        let bad_index = ASCII.replace("3 0 1 3\n", "3 0 1 9\n");
        assert_eq!(
            parse(bad_index.as_bytes()),
            Err(PlyError::BadIndex { face: 1, vertex: 9 })
        );
        let huge = ASCII.replace("element vertex 4", "element vertex 99999999999");
        assert!(matches!(
            parse(huge.as_bytes()),
            Err(PlyError::Truncated { .. })
        ));
        let b = binary(false);
        for cut in [b.len() - 1, b.len() - 14, b.len() - 40] {
            assert!(
                matches!(parse(&b[..cut]), Err(PlyError::Truncated { .. })),
                "cut {cut}"
            );
        }
        let nan = ASCII.replace("0 0 1.5 7", "0 0 nan 7");
        assert_eq!(
            parse(nan.as_bytes()),
            Err(PlyError::NonFinite { vertex: 3 })
        );
    }

    #[test]
    fn no_prefix_of_a_file_panics() {
        let b = binary(true);
        for n in 0..b.len() {
            let _ = parse(&b[..n]);
        }
        for n in 0..ASCII.len() {
            let _ = parse(&ASCII.as_bytes()[..n]);
        }
    }
}
