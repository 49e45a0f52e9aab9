//! ROS 1 bags, format 2.0 (what `rosbag record` and RealSense Viewer
//! write): a magic line, then records of a header (`name=value` fields
//! with 4-byte lengths) and data. Messages sit in chunks, uncompressed,
//! bz2 or lz4. The scan reads every record in order (so a bag whose index
//! was never written, because recording was killed, reads too) and stops
//! where the file is cut short.

use super::{decompress, Chunk, ChunkedBag, ChunkedFile, Connection, Loc, MsgRef};
use crate::error::{DataError, Result};
use std::collections::HashMap;
use std::io::{Read, Seek, SeekFrom};
use std::path::Path;

pub const MAGIC: &[u8] = b"#ROSBAG V2.0\n";

const OP_MSG_DATA: u8 = 0x02;
const OP_CHUNK: u8 = 0x05;
const OP_CONNECTION: u8 = 0x07;

/// The fields of a record header.
fn fields(h: &[u8]) -> std::result::Result<HashMap<String, Vec<u8>>, String> {
    let mut out = HashMap::new();
    let mut p = 0usize;
    while p < h.len() {
        if h.len() - p < 4 {
            return Err(format!("a header field length at offset {p} is cut short"));
        }
        let n = u32::from_le_bytes(h[p..p + 4].try_into().unwrap_or([0; 4])) as usize;
        p += 4;
        if h.len() - p < n {
            return Err(format!(
                "a header field at offset {p} declares {n} bytes but {} remain",
                h.len() - p
            ));
        }
        let f = &h[p..p + n];
        p += n;
        let eq = f
            .iter()
            .position(|&b| b == b'=')
            .ok_or_else(|| format!("a header field without '=' at offset {}", p - n))?;
        out.insert(
            String::from_utf8_lossy(&f[..eq]).into_owned(),
            f[eq + 1..].to_vec(),
        );
    }
    Ok(out)
}

fn field_u32(f: &HashMap<String, Vec<u8>>, name: &str) -> std::result::Result<u32, String> {
    f.get(name)
        .and_then(|v| v.as_slice().try_into().ok())
        .map(u32::from_le_bytes)
        .ok_or_else(|| format!("no 4-byte field {name:?}"))
}

fn field_str(f: &HashMap<String, Vec<u8>>, name: &str) -> std::result::Result<String, String> {
    f.get(name)
        .map(|v| String::from_utf8_lossy(v).into_owned())
        .ok_or_else(|| format!("no field {name:?}"))
}

struct Scan {
    conns: HashMap<u32, usize>,
    connections: Vec<Connection>,
    messages: Vec<MsgRef>,
    /// Messages of a connection not (yet) defined: the record number.
    orphans: usize,
}

impl Scan {
    /// One record (header fields, data location): connections and
    /// messages; chunk and index records are handled by the caller.
    fn record(
        &mut self,
        f: &HashMap<String, Vec<u8>>,
        data: &[u8],
        loc: Loc,
        header_stamp: Option<i64>,
    ) -> std::result::Result<(), String> {
        let op = f.get("op").and_then(|v| v.first().copied()).unwrap_or(0);
        match op {
            OP_CONNECTION => {
                let id = field_u32(f, "conn")?;
                let topic = field_str(f, "topic")?;
                let d = fields(data).map_err(|e| format!("connection {id}'s data: {e}"))?;
                let msgtype = field_str(&d, "type").unwrap_or_default();
                if let std::collections::hash_map::Entry::Vacant(e) = self.conns.entry(id) {
                    e.insert(self.connections.len());
                    self.connections
                        .push(Connection::new(&topic, &msgtype, "ros1"));
                }
            }
            OP_MSG_DATA => {
                let id = field_u32(f, "conn")?;
                let t = f
                    .get("time")
                    .filter(|v| v.len() == 8)
                    .ok_or("no 8-byte field \"time\"")?;
                let sec = u32::from_le_bytes(t[0..4].try_into().unwrap_or([0; 4])) as u64;
                let nsec = u32::from_le_bytes(t[4..8].try_into().unwrap_or([0; 4])) as u64;
                match self.conns.get(&id) {
                    Some(&conn) => self.messages.push(MsgRef {
                        conn,
                        log_time: sec * 1_000_000_000 + nsec,
                        loc,
                        header_stamp,
                    }),
                    None => self.orphans += 1,
                }
            }
            _ => {}
        }
        Ok(())
    }
}

/// A message record waiting for its connection: header fields, where its
/// bytes are, the stamp of its leading header.
type Pending = (HashMap<String, Vec<u8>>, Loc, Option<i64>);

/// One record inside a chunk: its header bytes, and where its data starts
/// and how long it is.
type Record<'a> = (&'a [u8], usize, usize);

/// Reads one record (`header_len`, header, `data_len`, data) from a byte
/// slice at `p`; `None` when the slice ends there.
fn record_at(b: &[u8], p: usize) -> std::result::Result<Option<Record<'_>>, String> {
    if p == b.len() {
        return Ok(None);
    }
    let u32_at = |q: usize| -> std::result::Result<usize, String> {
        b.get(q..q + 4)
            .and_then(|s| s.try_into().ok())
            .map(|s| u32::from_le_bytes(s) as usize)
            .ok_or_else(|| format!("a record length at offset {q} is cut short"))
    };
    let hl = u32_at(p)?;
    let h = b
        .get(p + 4..p + 4 + hl)
        .ok_or_else(|| format!("a record header at offset {p} declares {hl} bytes past the end"))?;
    let dl = u32_at(p + 4 + hl)?;
    let d0 = p + 8 + hl;
    if b.len() - d0.min(b.len()) < dl {
        return Err(format!(
            "a record at offset {p} declares {dl} data bytes past the end"
        ));
    }
    Ok(Some((h, d0, dl)))
}

/// Scans the file at `path` into its index.
pub fn open(path: &Path) -> Result<ChunkedBag> {
    let mut f = std::fs::File::open(path).map_err(|e| DataError::io(path, e))?;
    let size = f.metadata().map_err(|e| DataError::io(path, e))?.len();
    let mut magic = [0u8; 13];
    f.read_exact(&mut magic)
        .map_err(|_| DataError::invalid(path, "shorter than the ROS bag magic"))?;
    if magic != MAGIC {
        return Err(DataError::invalid(
            path,
            "not a ROS 1 bag of format 2.0 (expected #ROSBAG V2.0)",
        ));
    }
    let mut scan = Scan {
        conns: HashMap::new(),
        connections: Vec::new(),
        messages: Vec::new(),
        orphans: 0,
    };
    let mut chunks = Vec::new();
    let mut notes = Vec::new();
    let mut r = std::io::BufReader::new(f);
    let mut pos = 13u64;
    let mut pending: Vec<Pending> = Vec::new();
    while pos < size {
        let cut = |what: String| {
            format!("cut short at byte {pos}: {what}; every complete message before it was read")
        };
        if size - pos < 4 {
            notes.push(cut(format!(
                "{} bytes where a record needs at least 8",
                size - pos
            )));
            break;
        }
        let mut b4 = [0u8; 4];
        r.read_exact(&mut b4).map_err(|e| DataError::io(path, e))?;
        let hl = u32::from_le_bytes(b4) as u64;
        if hl > size - pos - 4 {
            notes.push(cut(format!(
                "a record header declares {hl} bytes, {} are left",
                size - pos - 4
            )));
            break;
        }
        let mut h = vec![0u8; hl as usize];
        r.read_exact(&mut h).map_err(|e| DataError::io(path, e))?;
        if size - pos - 4 - hl < 4 {
            notes.push(cut("a record's data length is missing".into()));
            break;
        }
        r.read_exact(&mut b4).map_err(|e| DataError::io(path, e))?;
        let dl = u32::from_le_bytes(b4) as u64;
        let d0 = pos + 8 + hl;
        if dl > size - d0 {
            notes.push(cut(format!(
                "a record declares {dl} data bytes, {} are left",
                size - d0
            )));
            break;
        }
        let fl = fields(&h)
            .map_err(|e| DataError::invalid(path, format!("record at byte {pos}: {e}")))?;
        let op = fl.get("op").and_then(|v| v.first().copied()).unwrap_or(0);
        if op == OP_CHUNK || op == OP_CONNECTION {
            let mut data = vec![0u8; dl as usize];
            r.read_exact(&mut data)
                .map_err(|e| DataError::io(path, e))?;
            if op == OP_CONNECTION {
                scan.record(
                    &fl,
                    &data,
                    Loc::File {
                        offset: d0,
                        len: dl,
                    },
                    None,
                )
                .map_err(|e| DataError::invalid(path, format!("record at byte {pos}: {e}")))?;
            } else {
                let k = chunks.len() as u32;
                match chunk(path, pos, d0, &fl, &data, k, &mut scan, &mut pending) {
                    Ok(c) => chunks.push(c),
                    Err(e) => notes.push(e),
                }
            }
        } else {
            if op == OP_MSG_DATA {
                pending.push((
                    fl,
                    Loc::File {
                        offset: d0,
                        len: dl,
                    },
                    None,
                ));
            }
            r.seek(SeekFrom::Current(dl as i64))
                .map_err(|e| DataError::io(path, e))?;
        }
        pos = d0 + dl;
    }
    // Messages recorded before their connection record (the
    // connection records also come at the end, with the index).
    for (fl, loc, stamp) in std::mem::take(&mut pending) {
        scan.record(&fl, &[], loc, stamp)
            .map_err(|e| DataError::invalid(path, e))?;
    }
    if scan.orphans > 0 {
        notes.push(format!(
            "{} messages name a connection no connection record defines; they are left out",
            scan.orphans
        ));
    }
    // File order, which for a well-formed bag is time order per chunk.
    Ok(ChunkedBag {
        format: "ros1 bag",
        data: ChunkedFile::open(path, chunks)?,
        connections: scan.connections,
        messages: scan.messages,
        notes,
    })
}

/// Indexes one chunk's records; messages whose connection comes later are
/// kept in `pending`. An error is a note naming the chunk.
#[allow(clippy::too_many_arguments)]
fn chunk(
    path: &Path,
    pos: u64,
    d0: u64,
    fl: &HashMap<String, Vec<u8>>,
    data: &[u8],
    k: u32,
    scan: &mut Scan,
    pending: &mut Vec<Pending>,
) -> std::result::Result<Chunk, String> {
    let what = format!("chunk at byte {pos}");
    let bad = |e: String| format!("{what}: {e}; its messages are left out");
    let compression = field_str(fl, "compression").map_err(bad)?;
    let size = field_u32(fl, "size").map_err(bad)? as u64;
    let bytes = decompress(path, &what, &compression, data, size)
        .map_err(|e| format!("{e}; its messages are left out"))?;
    let (m0, p0) = (scan.messages.len(), pending.len());
    let mut p = 0usize;
    let res = (|| -> std::result::Result<(), String> {
        while let Some((h, d, dl)) = record_at(&bytes, p)? {
            let f = fields(h)?;
            let loc = Loc::Chunk {
                chunk: k,
                offset: d as u64,
                len: dl as u64,
            };
            let op = f.get("op").and_then(|v| v.first().copied()).unwrap_or(0);
            if op == OP_MSG_DATA {
                let stamp = super::leading_stamp(&bytes[d..d + dl], super::Serialization::Ros1);
                pending.push((f, loc, stamp));
            } else {
                scan.record(&f, &bytes[d..d + dl], loc, None)?;
            }
            p = d + dl;
        }
        Ok(())
    })();
    if let Err(e) = res {
        scan.messages.truncate(m0);
        pending.truncate(p0);
        return Err(bad(format!("at offset {p} of its decompressed bytes: {e}")));
    }
    Ok(Chunk {
        offset: d0,
        len: data.len() as u64,
        compression,
        size,
    })
}
