//! MCAP, the default storage of rosbag2 since Iron: a magic, then records
//! (`opcode: u8`, `length: u64`, content), messages either at the top
//! level or inside chunks (uncompressed, zstd or lz4). The scan reads the
//! data section in order and stops at `DataEnd`, the footer, or where the
//! file is cut short; the summary section and indexes are not needed.

use super::{decompress, Chunk, ChunkedBag, ChunkedFile, Connection, Loc, MsgRef};
use crate::error::{DataError, Result};
use std::collections::HashMap;
use std::io::{Read, Seek, SeekFrom};
use std::path::Path;

pub const MAGIC: &[u8] = b"\x89MCAP0\r\n";

const OP_SCHEMA: u8 = 0x03;
const OP_CHANNEL: u8 = 0x04;
const OP_MESSAGE: u8 = 0x05;
const OP_CHUNK: u8 = 0x06;
const OP_FOOTER: u8 = 0x02;
const OP_DATA_END: u8 = 0x0f;

/// A little-endian cursor over one record's content; every read checks
/// the bytes are there and names the record in its error.
pub(crate) struct Cur<'a> {
    pub b: &'a [u8],
    pub pos: usize,
}

impl<'a> Cur<'a> {
    pub fn new(b: &'a [u8]) -> Self {
        Cur { b, pos: 0 }
    }
    pub fn take(&mut self, n: usize) -> std::result::Result<&'a [u8], String> {
        if self.b.len() - self.pos < n {
            return Err(format!(
                "needs {n} bytes at offset {} but only {} remain",
                self.pos,
                self.b.len() - self.pos
            ));
        }
        let s = &self.b[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }
    pub fn u16(&mut self) -> std::result::Result<u16, String> {
        Ok(u16::from_le_bytes(
            self.take(2)?.try_into().unwrap_or([0; 2]),
        ))
    }
    pub fn u32(&mut self) -> std::result::Result<u32, String> {
        Ok(u32::from_le_bytes(
            self.take(4)?.try_into().unwrap_or([0; 4]),
        ))
    }
    pub fn u64(&mut self) -> std::result::Result<u64, String> {
        Ok(u64::from_le_bytes(
            self.take(8)?.try_into().unwrap_or([0; 8]),
        ))
    }
    pub fn string(&mut self) -> std::result::Result<String, String> {
        let n = self.u32()? as usize;
        let s = self.take(n)?;
        String::from_utf8(s.to_vec()).map_err(|_| "a string that is not UTF-8".to_string())
    }
}

struct Scan {
    schemas: HashMap<u16, String>,
    channels: HashMap<u16, usize>,
    connections: Vec<Connection>,
    messages: Vec<MsgRef>,
    unknown_channel: usize,
}

impl Scan {
    /// One schema, channel or message record (top level or in a chunk).
    fn record(&mut self, op: u8, content: &[u8], loc: Loc) -> std::result::Result<(), String> {
        let mut c = Cur::new(content);
        match op {
            OP_SCHEMA => {
                let id = c.u16()?;
                let name = c.string()?;
                self.schemas.insert(id, name);
            }
            OP_CHANNEL => {
                let id = c.u16()?;
                let schema = c.u16()?;
                let topic = c.string()?;
                let encoding = c.string()?;
                if self.channels.contains_key(&id) {
                    return Ok(());
                }
                let msgtype = self.schemas.get(&schema).cloned().unwrap_or_default();
                self.channels.insert(id, self.connections.len());
                self.connections
                    .push(Connection::new(&topic, &msgtype, &encoding));
            }
            OP_MESSAGE => {
                let channel = c.u16()?;
                let _seq = c.u32()?;
                let log_time = c.u64()?;
                let _publish = c.u64()?;
                let head = c.pos as u64;
                let loc = match loc {
                    Loc::File { offset, len } => Loc::File {
                        offset: offset + head,
                        len: len - head,
                    },
                    Loc::Chunk { chunk, offset, len } => Loc::Chunk {
                        chunk,
                        offset: offset + head,
                        len: len - head,
                    },
                    Loc::Row(r) => Loc::Row(r),
                };
                match self.channels.get(&channel) {
                    Some(&conn) => self.messages.push(MsgRef {
                        conn,
                        log_time,
                        loc,
                        header_stamp: self.connections[conn]
                            .serialization
                            .and_then(|s| super::leading_stamp(&content[c.pos..], s)),
                    }),
                    None => self.unknown_channel += 1,
                }
            }
            _ => {}
        }
        Ok(())
    }
}

/// Scans the file at `path` into its index.
pub fn open(path: &Path) -> Result<ChunkedBag> {
    let mut f = std::fs::File::open(path).map_err(|e| DataError::io(path, e))?;
    let size = f.metadata().map_err(|e| DataError::io(path, e))?.len();
    let mut magic = [0u8; 8];
    f.read_exact(&mut magic)
        .map_err(|_| DataError::invalid(path, "shorter than the MCAP magic"))?;
    if magic != MAGIC {
        return Err(DataError::invalid(path, "not an MCAP file (bad magic)"));
    }
    let mut scan = Scan {
        schemas: HashMap::new(),
        channels: HashMap::new(),
        connections: Vec::new(),
        messages: Vec::new(),
        unknown_channel: 0,
    };
    let mut chunks = Vec::new();
    let mut notes = Vec::new();
    let mut pos = 8u64;
    let mut r = std::io::BufReader::new(f);
    let mut finished = false;
    while pos < size {
        if size - pos < 9 {
            notes.push(format!(
                    "cut short at byte {pos}: {} bytes where a record header needs 9; every complete message before it was read",
                    size - pos
                ));
            break;
        }
        let mut head = [0u8; 9];
        r.read_exact(&mut head)
            .map_err(|e| DataError::io(path, e))?;
        let op = head[0];
        let len = u64::from_le_bytes(head[1..9].try_into().unwrap_or([0; 8]));
        let start = pos + 9;
        if len > size - start {
            notes.push(format!(
                    "cut short at byte {pos}: a record (opcode 0x{op:02x}) declares {len} bytes but the file has {} left; every complete message before it was read",
                    size - start
                ));
            break;
        }
        match op {
            OP_FOOTER | OP_DATA_END => {
                finished = true;
                break;
            }
            OP_SCHEMA | OP_CHANNEL | OP_MESSAGE | OP_CHUNK => {
                if len > super::MAX_CHUNK_BYTES {
                    return Err(DataError::invalid(
                            path,
                            format!("record at byte {pos}: {len} bytes, more than psg4d reads in one record"),
                        ));
                }
                let mut content = vec![0u8; len as usize];
                r.read_exact(&mut content)
                    .map_err(|e| DataError::io(path, e))?;
                if op == OP_CHUNK {
                    let k = chunks.len() as u32;
                    match chunk(path, pos, start, &content, k, &mut scan) {
                        Ok(c) => chunks.push(c),
                        Err(e) => notes.push(e),
                    }
                } else {
                    scan.record(op, &content, Loc::File { offset: start, len })
                        .map_err(|e| {
                            DataError::invalid(
                                path,
                                format!("record at byte {pos} (opcode 0x{op:02x}): {e}"),
                            )
                        })?;
                }
            }
            _ => {
                r.seek(SeekFrom::Current(len as i64))
                    .map_err(|e| DataError::io(path, e))?;
            }
        }
        pos = start + len;
    }
    if !finished && notes.is_empty() {
        notes.push(format!(
                "no footer: the recording ends after its last complete record at byte {pos} (cut short while recording?); every message was read"
            ));
    }
    if scan.unknown_channel > 0 {
        notes.push(format!(
            "{} messages name a channel no Channel record defines; they are left out",
            scan.unknown_channel
        ));
    }
    Ok(ChunkedBag {
        format: "rosbag2 mcap",
        data: ChunkedFile::open(path, chunks)?,
        connections: scan.connections,
        messages: scan.messages,
        notes,
    })
}

/// Parses one chunk record (its content at file offset `start`), indexing
/// the records inside; an error is a note naming the chunk (the other
/// chunks still read).
fn chunk(
    path: &Path,
    pos: u64,
    start: u64,
    content: &[u8],
    k: u32,
    scan: &mut Scan,
) -> std::result::Result<Chunk, String> {
    let what = format!("chunk at byte {pos}");
    let bad = |e: String| format!("{what}: {e}; its messages are left out");
    let mut c = Cur::new(content);
    let _start_time = c.u64().map_err(bad)?;
    let _end_time = c.u64().map_err(bad)?;
    let size = c.u64().map_err(bad)?;
    let _crc = c.u32().map_err(bad)?;
    let compression = c.string().map_err(bad)?;
    let n = c.u64().map_err(bad)?;
    let data = c.take(n as usize).map_err(bad)?;
    let offset = start + c.pos as u64 - n;
    let bytes = decompress(path, &what, &compression, data, size)
        .map_err(|e| format!("{e}; its messages are left out"))?;
    let mut inner = Cur::new(&bytes);
    let before = scan.messages.len();
    while inner.pos < bytes.len() {
        let at = inner.pos as u64;
        let rec = (|| -> std::result::Result<(), String> {
            let op = inner.take(1)?[0];
            let len = inner.u64()?;
            let body_at = inner.pos as u64;
            let body = inner.take(usize::try_from(len).map_err(|_| "record too long")?)?;
            scan.record(
                op,
                body,
                Loc::Chunk {
                    chunk: k,
                    offset: body_at,
                    len,
                },
            )
        })();
        if let Err(e) = rec {
            scan.messages.truncate(before);
            return Err(bad(format!(
                "record at offset {at} of its decompressed bytes: {e}"
            )));
        }
    }
    Ok(Chunk {
        offset,
        len: n,
        compression,
        size,
    })
}
