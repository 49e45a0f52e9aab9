//! NPY and NPZ arrays through `npyz` (and `zip` for the archive), converted
//! to the element types the readers need, with shape and dtype checks.

use crate::error::{DataError, Result};
use npyz::{NpyFile, Order, TypeChar, WriterBuilder};
use std::io::{Cursor, Read, Write};
use std::path::Path;

/// An array read from NPY: its shape (C order) and its values.
#[derive(Debug, Clone, PartialEq)]
pub struct Array<T> {
    pub shape: Vec<u64>,
    pub data: Vec<T>,
}

fn read_file(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|e| DataError::io(path, e))
}

fn describe(npy: &NpyFile<impl Read>) -> String {
    match npy.dtype() {
        npyz::DType::Plain(t) => t.to_string(),
        other => format!("{other:?}"),
    }
}

fn values<T, R: Read>(npy: NpyFile<R>, path: &Path) -> Result<(Vec<u64>, Order, Vec<T>)>
where
    T: npyz::Deserialize,
{
    let shape = npy.shape().to_vec();
    let order = npy.order();
    let expected: u64 = shape.iter().product();
    let data = npy.into_vec::<T>().map_err(|e| {
        DataError::invalid(path, format!("truncated or unreadable NPY data ({e}); expected {expected} values for shape {shape:?}"))
    })?;
    Ok((shape, order, data))
}

/// C-order copy of a 2-D Fortran-order array.
fn to_c_order<T: Copy>(shape: &[u64], order: Order, data: Vec<T>) -> Vec<T> {
    if order == Order::C || shape.len() != 2 {
        return data;
    }
    let (h, w) = (shape[0] as usize, shape[1] as usize);
    let mut out = Vec::with_capacity(data.len());
    for y in 0..h {
        for x in 0..w {
            out.push(data[x * h + y]);
        }
    }
    out
}

/// Parses an NPY header and checks that the data it declares fits in the
/// bytes that follow it, so a header claiming a huge shape over a tiny file
/// is refused before anything is allocated for it.
fn parse_header<'a>(bytes: &'a [u8], path: &Path) -> Result<NpyFile<Cursor<&'a [u8]>>> {
    // The preamble first: a header length past the end of the file would
    // otherwise be allocated before it is read.
    if bytes.len() >= 10 && bytes.starts_with(b"\x93NUMPY") {
        let (len, start) = match bytes[6] {
            1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
            _ if bytes.len() >= 12 => (
                u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
                12,
            ),
            _ => (usize::MAX, 12),
        };
        if len > bytes.len().saturating_sub(start) {
            return Err(DataError::invalid(
                path,
                format!(
                    "the NPY header claims {len} bytes, but the file holds {} bytes in all",
                    bytes.len()
                ),
            ));
        }
    }
    let npy = NpyFile::new(Cursor::new(bytes))
        .map_err(|e| DataError::invalid(path, format!("not a valid NPY file ({e})")))?;
    if let npyz::DType::Plain(t) = npy.dtype() {
        let shape = npy.shape().to_vec();
        let need = shape
            .iter()
            .try_fold(t.size_field(), |n, &d| n.checked_mul(d));
        let have = bytes.len() as u64;
        if need.is_none_or(|n| n > have) {
            return Err(DataError::invalid(
                path,
                format!(
                    "the NPY header declares shape {shape:?} of {}-byte values ({} bytes of data), but the file holds {have} bytes in all",
                    t.size_field(),
                    need.map_or("more than 2^64".to_string(), |n| n.to_string())
                ),
            ));
        }
    }
    Ok(npy)
}

macro_rules! read_as {
    ($npy:expr, $path:expr, $t:ty, $conv:expr) => {{
        let (shape, order, data) = values::<$t, _>($npy, $path)?;
        let conv = $conv;
        let mut out = Vec::with_capacity(data.len());
        for v in data {
            out.push(conv(v)?);
        }
        (shape.clone(), to_c_order(&shape, order, out))
    }};
}

/// Reads non-negative integer labels (any integer dtype) from NPY bytes.
pub fn ids_from_npy(bytes: &[u8], path: &Path) -> Result<Array<u32>> {
    let npy = parse_header(bytes, path)?;
    let desc = describe(&npy);
    let npyz::DType::Plain(t) = npy.dtype() else {
        return Err(DataError::invalid(
            path,
            format!("expected an integer array, found dtype {desc}"),
        ));
    };
    let neg = |v: i64| -> Result<u32> {
        u32::try_from(v)
            .map_err(|_| DataError::invalid(path, format!("label {v} outside 0..=4294967295")))
    };
    let (shape, data) = match (t.type_char(), t.size_field()) {
        (TypeChar::Uint, 1) => read_as!(npy, path, u8, |v: u8| Ok::<_, DataError>(v as u32)),
        (TypeChar::Uint, 2) => read_as!(npy, path, u16, |v: u16| Ok::<_, DataError>(v as u32)),
        (TypeChar::Uint, 4) => read_as!(npy, path, u32, Ok::<_, DataError>),
        (TypeChar::Uint, 8) => {
            read_as!(npy, path, u64, |v: u64| neg(v.min(i64::MAX as u64) as i64))
        }
        (TypeChar::Int, 1) => read_as!(npy, path, i8, |v: i8| neg(v as i64)),
        (TypeChar::Int, 2) => read_as!(npy, path, i16, |v: i16| neg(v as i64)),
        (TypeChar::Int, 4) => read_as!(npy, path, i32, |v: i32| neg(v as i64)),
        (TypeChar::Int, 8) => read_as!(npy, path, i64, neg),
        (TypeChar::Bool, 1) => read_as!(npy, path, bool, |v: bool| Ok::<_, DataError>(v as u32)),
        _ => {
            return Err(DataError::invalid(
                path,
                format!("expected an integer array, found dtype {desc}"),
            ))
        }
    };
    Ok(Array { shape, data })
}

/// Reads floating-point values (f32 or f64, or integers) as f64 from NPY bytes.
pub fn floats_from_npy(bytes: &[u8], path: &Path) -> Result<Array<f64>> {
    let npy = parse_header(bytes, path)?;
    let desc = describe(&npy);
    let npyz::DType::Plain(t) = npy.dtype() else {
        return Err(DataError::invalid(
            path,
            format!("expected a numeric array, found dtype {desc}"),
        ));
    };
    let ok = Ok::<f64, DataError>;
    let (shape, data) = match (t.type_char(), t.size_field()) {
        (TypeChar::Float, 4) => read_as!(npy, path, f32, |v: f32| ok(v as f64)),
        (TypeChar::Float, 8) => read_as!(npy, path, f64, ok),
        (TypeChar::Uint, 2) => read_as!(npy, path, u16, |v: u16| ok(v as f64)),
        (TypeChar::Int, 4) => read_as!(npy, path, i32, |v: i32| ok(v as f64)),
        (TypeChar::Int, 8) => read_as!(npy, path, i64, |v: i64| ok(v as f64)),
        _ => {
            return Err(DataError::invalid(
                path,
                format!("expected a float array, found dtype {desc}"),
            ))
        }
    };
    Ok(Array { shape, data })
}

/// Reads integer labels from an NPY file.
pub fn read_npy_ids(path: &Path) -> Result<Array<u32>> {
    ids_from_npy(&read_file(path)?, path)
}

/// Reads float values from an NPY file.
pub fn read_npy_floats(path: &Path) -> Result<Array<f64>> {
    floats_from_npy(&read_file(path)?, path)
}

/// Checks that an array has exactly `expected` as its shape.
pub fn expect_shape<T>(a: &Array<T>, expected: &[u64], path: &Path, what: &str) -> Result<()> {
    if a.shape != expected {
        return Err(DataError::invalid(
            path,
            format!("{what}: expected shape {expected:?}, found {:?}", a.shape),
        ));
    }
    Ok(())
}

/// The raw bytes of member `<name>.npy` of an NPZ archive, or `None` when
/// the archive has no such member. A member that unpacks to more than
/// `limit` bytes is refused (see [`npy_limit`]).
pub fn npz_member(path: &Path, name: &str, limit: u64) -> Result<Option<Vec<u8>>> {
    let file = std::fs::File::open(path).map_err(|e| DataError::io(path, e))?;
    let mut zip = zip::ZipArchive::new(file)
        .map_err(|e| DataError::invalid(path, format!("not a valid NPZ (zip) archive ({e})")))?;
    let member = format!("{name}.npy");
    let mut entry = match zip.by_name(&member) {
        Ok(e) => e,
        Err(zip::result::ZipError::FileNotFound) => return Ok(None),
        Err(e) => {
            return Err(DataError::invalid(
                path,
                format!("cannot read member {member} ({e})"),
            ))
        }
    };
    // A member may unpack to no more than `limit` bytes, whatever its
    // header says: the bound on a zip bomb.
    let too_big = |n: String| {
        DataError::invalid(
            path,
            format!(
                "member {member} unpacks to {n} bytes, over the {limit} bytes this array may take"
            ),
        )
    };
    if entry.size() > limit {
        return Err(too_big(entry.size().to_string()));
    }
    let mut bytes = Vec::with_capacity(entry.size() as usize);
    (&mut entry)
        .take(limit + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| DataError::invalid(path, format!("cannot read member {member} ({e})")))?;
    if bytes.len() as u64 > limit {
        return Err(too_big(format!("more than {limit}")));
    }
    Ok(Some(bytes))
}

/// The most bytes an NPY array of `values` elements of at most 8 bytes
/// each may take, with room for its header: the bound for NPZ members.
pub fn npy_limit(values: u64) -> u64 {
    values.saturating_mul(8).saturating_add(1 << 16)
}

/// Names of the arrays in an NPZ archive.
pub fn npz_names(path: &Path) -> Result<Vec<String>> {
    let file = std::fs::File::open(path).map_err(|e| DataError::io(path, e))?;
    let zip = zip::ZipArchive::new(file)
        .map_err(|e| DataError::invalid(path, format!("not a valid NPZ (zip) archive ({e})")))?;
    Ok(zip
        .file_names()
        .filter_map(npyz::npz::array_name_from_file_name)
        .map(str::to_string)
        .collect())
}

/// Encodes an array as NPY bytes (C order, native little-endian dtype).
pub fn npy_bytes<T>(shape: &[u64], data: &[T]) -> Vec<u8>
where
    T: npyz::Serialize + npyz::AutoSerialize + Copy,
{
    let mut out = Vec::new();
    {
        let mut w = npyz::WriteOptions::new()
            .default_dtype()
            .shape(shape)
            .writer(&mut out)
            .begin_nd()
            .expect("writing to memory");
        w.extend(data.iter().copied()).expect("writing to memory");
        w.finish().expect("writing to memory");
    }
    out
}

/// Writes an NPY file.
pub fn write_npy<T>(path: &Path, shape: &[u64], data: &[T]) -> Result<()>
where
    T: npyz::Serialize + npyz::AutoSerialize + Copy,
{
    psg4d_core::io::write_atomic(path, &npy_bytes(shape, data)).map_err(|e| DataError::io(path, e))
}

/// Writes an NPZ archive of already-encoded NPY members `(name, bytes)`.
pub fn write_npz(path: &Path, members: &[(&str, Vec<u8>)]) -> Result<()> {
    let mut buf = Cursor::new(Vec::new());
    {
        let mut zip = zip::ZipWriter::new(&mut buf);
        let opts = zip::write::SimpleFileOptions::default()
            .compression_method(zip::CompressionMethod::Deflated);
        for (name, bytes) in members {
            zip.start_file(format!("{name}.npy"), opts)
                .and_then(|_| zip.write_all(bytes).map_err(Into::into))
                .map_err(|e| {
                    DataError::invalid(path, format!("cannot write NPZ member {name} ({e})"))
                })?;
        }
        zip.finish()
            .map_err(|e| DataError::invalid(path, format!("cannot finish NPZ ({e})")))?;
    }
    psg4d_core::io::write_atomic(path, buf.get_ref()).map_err(|e| DataError::io(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn npy_round_trip_and_errors() {
        let p = Path::new("x.npy");
        let bytes = npy_bytes(&[2, 3], &[0i64, 1, 2, 3, 4, 5]);
        let a = ids_from_npy(&bytes, p).unwrap();
        assert_eq!(a.shape, vec![2, 3]);
        assert_eq!(a.data, vec![0, 1, 2, 3, 4, 5]);
        let err = ids_from_npy(&bytes[..bytes.len() - 5], p)
            .unwrap_err()
            .to_string();
        assert!(
            err.starts_with("x.npy: truncated or unreadable NPY data"),
            "{err}"
        );
        assert!(err.ends_with("expected 6 values for shape [2, 3]"), "{err}");
        let f = npy_bytes(&[2], &[1.5f32, -2.0]);
        assert_eq!(floats_from_npy(&f, p).unwrap().data, vec![1.5, -2.0]);
        assert_eq!(
            ids_from_npy(&f, p).unwrap_err().to_string(),
            "x.npy: expected an integer array, found dtype <f4"
        );
        let neg = npy_bytes(&[1], &[-3i32]);
        assert_eq!(
            ids_from_npy(&neg, p).unwrap_err().to_string(),
            "x.npy: label -3 outside 0..=4294967295"
        );
        // A header length past the end of the file is refused before it is read.
        let mut long = bytes.clone();
        long[6] = 2;
        long[8..12].copy_from_slice(&0x7fff_ffffu32.to_le_bytes());
        assert_eq!(
            ids_from_npy(&long, p).unwrap_err().to_string(),
            format!(
                "x.npy: the NPY header claims 2147483647 bytes, but the file holds {} bytes in all",
                long.len()
            )
        );
        assert!(ids_from_npy(b"garbage", p)
            .unwrap_err()
            .to_string()
            .starts_with("x.npy: not a valid NPY file"));
    }
}
