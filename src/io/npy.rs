//! Minimal reader (and float64 writer, for snapshots) of NumPy `.npy` arrays (format versions 1–3), little-endian
//! float32 or float64, C order — what `numpy.save` writes. Frames are read one at a
//! time by seeking, never the whole file into memory.

use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use thiserror::Error;

#[derive(Debug, Error)]
#[error("{path}: {message}")]
pub struct NpyError {
    pub path: String,
    pub message: String,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dtype {
    F4,
    F8,
}

pub struct NpyArray {
    path: PathBuf,
    file: BufReader<File>,
    data_offset: u64,
    pub dtype: Dtype,
    pub shape: Vec<usize>,
    buf: Vec<u8>,
}

fn field<'a>(header: &'a str, key: &str) -> Option<&'a str> {
    let k = format!("'{key}':");
    let i = header.find(&k)? + k.len();
    Some(header[i..].trim_start())
}

impl NpyArray {
    pub fn open(path: &Path) -> Result<NpyArray, NpyError> {
        let err = |m: String| NpyError {
            path: path.display().to_string(),
            message: m,
        };
        let f = File::open(path).map_err(|e| err(format!("cannot open: {e}")))?;
        let mut file = BufReader::new(f);
        let mut magic = [0u8; 8];
        file.read_exact(&mut magic)
            .map_err(|e| err(format!("not a .npy file: {e}")))?;
        if &magic[..6] != b"\x93NUMPY" {
            return Err(err("not a .npy file (bad magic)".into()));
        }
        let major = magic[6];
        let header_len = match major {
            1 => {
                let mut b = [0u8; 2];
                file.read_exact(&mut b).map_err(|e| err(e.to_string()))?;
                u16::from_le_bytes(b) as usize
            }
            2 | 3 => {
                let mut b = [0u8; 4];
                file.read_exact(&mut b).map_err(|e| err(e.to_string()))?;
                u32::from_le_bytes(b) as usize
            }
            v => return Err(err(format!("unsupported .npy format version {v}"))),
        };
        let mut h = vec![0u8; header_len];
        file.read_exact(&mut h)
            .map_err(|e| err(format!("truncated header: {e}")))?;
        let header = String::from_utf8_lossy(&h).to_string();
        let descr = field(&header, "descr").ok_or_else(|| err("header has no descr".into()))?;
        let dtype = if descr.starts_with("'<f8'") || descr.starts_with("'float64'") {
            Dtype::F8
        } else if descr.starts_with("'<f4'") || descr.starts_with("'float32'") {
            Dtype::F4
        } else {
            return Err(err(format!(
                "dtype {}: allowed little-endian float32 ('<f4') or float64 ('<f8')",
                descr.split(',').next().unwrap_or(descr)
            )));
        };
        let fortran = field(&header, "fortran_order")
            .ok_or_else(|| err("header has no fortran_order".into()))?;
        if !fortran.starts_with("False") {
            return Err(err(
                "Fortran-ordered array: save it in C order (numpy.ascontiguousarray)".into(),
            ));
        }
        let shape_s = field(&header, "shape").ok_or_else(|| err("header has no shape".into()))?;
        let inner = shape_s
            .strip_prefix('(')
            .and_then(|s| s.split(')').next())
            .ok_or_else(|| err(format!("malformed shape {shape_s}")))?;
        let shape: Result<Vec<usize>, _> = inner
            .split(',')
            .map(|x| x.trim())
            .filter(|x| !x.is_empty())
            .map(|x| x.parse::<usize>())
            .collect();
        let shape = shape.map_err(|_| err(format!("malformed shape ({inner})")))?;
        let data_offset = (if major == 1 { 10 } else { 12 } + header_len) as u64;
        let size = if dtype == Dtype::F8 { 8 } else { 4 };
        let expected = data_offset + (shape.iter().product::<usize>() * size) as u64;
        let actual = file
            .get_ref()
            .metadata()
            .map_err(|e| err(e.to_string()))?
            .len();
        if actual < expected {
            return Err(err(format!(
                "truncated: {actual} bytes, the header promises {expected}"
            )));
        }
        Ok(NpyArray {
            path: path.to_path_buf(),
            file,
            data_offset,
            dtype,
            shape,
            buf: Vec::new(),
        })
    }

    /// Values per leading index (the product of the other dimensions).
    pub fn frame_len(&self) -> usize {
        self.shape[1..].iter().product()
    }

    /// Reads the values of leading index `k` into `out` (length `frame_len`).
    pub fn read_frame(&mut self, k: usize, out: &mut [f64]) -> Result<(), NpyError> {
        let len = self.frame_len();
        let size = if self.dtype == Dtype::F8 { 8 } else { 4 };
        let err = |m: String| NpyError {
            path: self.path.display().to_string(),
            message: m,
        };
        self.file
            .seek(SeekFrom::Start(self.data_offset + (k * len * size) as u64))
            .map_err(|e| err(e.to_string()))?;
        self.buf.resize(len * size, 0);
        self.file
            .read_exact(&mut self.buf)
            .map_err(|e| err(format!("frame {k}: {e}")))?;
        for (o, c) in out.iter_mut().zip(self.buf.chunks_exact(size)) {
            *o = if size == 8 {
                f64::from_le_bytes(c.try_into().expect("8 bytes"))
            } else {
                f32::from_le_bytes(c.try_into().expect("4 bytes")) as f64
            };
        }
        Ok(())
    }
}

/// Writes a little-endian float64 C-order array (format version 1.0) to `path`.
pub fn write_f64(path: &Path, shape: &[usize], data: &[f64]) -> std::io::Result<()> {
    use std::io::Write;
    debug_assert_eq!(shape.iter().product::<usize>(), data.len());
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let shape_txt = if dims.len() == 1 {
        format!("({},)", dims[0])
    } else {
        format!("({})", dims.join(", "))
    };
    let mut header = format!("{{'descr': '<f8', 'fortran_order': False, 'shape': {shape_txt}, }}");
    // Magic (6) + version (2) + length (2) + header + '\n' is a multiple of 64.
    let unpadded = 10 + header.len() + 1;
    header.push_str(&" ".repeat(unpadded.div_ceil(64) * 64 - unpadded));
    header.push('\n');
    let mut w = std::io::BufWriter::new(File::create(path)?);
    w.write_all(b"\x93NUMPY\x01\x00")?;
    w.write_all(&(header.len() as u16).to_le_bytes())?;
    w.write_all(header.as_bytes())?;
    for v in data {
        w.write_all(&v.to_le_bytes())?;
    }
    w.flush()
}
