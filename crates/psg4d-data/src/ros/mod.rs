//! Robot recordings as videos: rosbag2 (MCAP and SQLite3 storage, CDR
//! messages) and ROS 1 bags (v2.0, chunks uncompressed, bz2 or lz4), the
//! format RealSense tools also write.
//!
//! A container reader ([`Bag`]) scans the file once and keeps an index of
//! every message (connection, log time, where its bytes are), not the
//! bytes; [`video::BagVideo`] picks a colour and a depth stream, pairs
//! them by header stamp and decodes a frame when it is asked for. A
//! recording cut short (a crash, a full disk) keeps every complete message
//! before the cut, and the reader says where it stopped.

pub mod bag1;
pub mod convert;
pub mod db3;
pub mod images;
pub mod mcap;
pub mod mcap_write;
pub mod msg;
pub mod realsense;
pub mod results;
pub mod tf;
pub mod undistort;
pub mod video;

use crate::error::{DataError, Result};
use std::path::{Path, PathBuf};

/// How a connection's messages are serialised.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Serialization {
    /// ROS 2's CDR (with its 4-byte encapsulation header).
    Cdr,
    /// ROS 1's serialisation (no alignment, no encapsulation).
    Ros1,
}

/// One topic as recorded (a connection in ROS 1 terms, a channel in MCAP).
#[derive(Debug, Clone, PartialEq)]
pub struct Connection {
    pub topic: String,
    /// The type in ROS 2 spelling, `sensor_msgs/msg/Image` (ROS 1's
    /// `sensor_msgs/Image` is rewritten).
    pub msgtype: String,
    /// The message encoding as recorded (`cdr`, `ros1`, …).
    pub encoding: String,
    /// `None` for an encoding psg4d does not read (listed, never decoded).
    pub serialization: Option<Serialization>,
}

impl Connection {
    pub fn new(topic: &str, msgtype: &str, encoding: &str) -> Self {
        Connection {
            topic: topic.to_string(),
            msgtype: ros2_type(msgtype),
            encoding: encoding.to_string(),
            serialization: match encoding {
                "cdr" => Some(Serialization::Cdr),
                "ros1" => Some(Serialization::Ros1),
                _ => None,
            },
        }
    }
}

/// Where one message's bytes are.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Loc {
    /// At `offset` in the file, `len` bytes.
    File { offset: u64, len: u64 },
    /// In chunk `chunk` (see the reader's chunk list), `len` bytes at
    /// `offset` of its decompressed bytes.
    Chunk { chunk: u32, offset: u64, len: u64 },
    /// A row of a SQLite3 bag's `messages` table.
    Row(i64),
}

/// One message in the index.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MsgRef {
    /// Index into [`Bag::connections`].
    pub conn: usize,
    /// Time it was recorded, nanoseconds since the epoch.
    pub log_time: u64,
    pub loc: Loc,
    /// The stamp of the `std_msgs/Header` the message would start with,
    /// read while scanning when its bytes were at hand (meaningful only
    /// for types that start with a header, such as images).
    pub header_stamp: Option<i64>,
}

/// The stamp of the `std_msgs/Header` a message starts with (`None`
/// where the bytes do not hold one).
pub fn leading_stamp(b: &[u8], s: Serialization) -> Option<i64> {
    let mut d = msg::De::new(b, s).ok()?;
    msg::header(&mut d).ok().map(|h| h.stamp_ns)
}

/// An opened recording.
pub trait Bag: Send + Sync {
    /// The file (or bag folder) it was opened from.
    fn path(&self) -> &Path;
    /// `"rosbag2 mcap"`, `"rosbag2 sqlite3"` or `"ros1 bag"`.
    fn format(&self) -> &'static str;
    fn connections(&self) -> &[Connection];
    /// Every complete message, in file order.
    fn messages(&self) -> &[MsgRef];
    /// The bytes of one message.
    fn read(&self, m: &MsgRef) -> Result<Vec<u8>> {
        self.read_prefix(m, u64::MAX)
    }
    /// At most the first `n` bytes of one message (a header's stamp
    /// without the image behind it).
    fn read_prefix(&self, m: &MsgRef, n: u64) -> Result<Vec<u8>>;
    /// What the scan noticed: where a cut-short file stopped, records it
    /// did not read.
    fn notes(&self) -> &[String];
}

/// Whether `path` looks like a recording: a `.mcap`, `.db3` or `.bag`
/// file, or a rosbag2 folder (with `metadata.yaml`).
pub fn is_bag(path: &Path) -> bool {
    if path.is_dir() {
        return path.join("metadata.yaml").is_file();
    }
    matches!(
        path.extension().and_then(|e| e.to_str()),
        Some("mcap" | "db3" | "bag")
    )
}

/// The storage file of a rosbag2 folder: its one `.mcap` or `.db3` file
/// (a split bag's files are not supported yet, and say so).
fn storage_file(dir: &Path) -> Result<PathBuf> {
    let rd = std::fs::read_dir(dir).map_err(|e| DataError::io(dir, e))?;
    let mut found = Vec::new();
    for e in rd {
        let p = e.map_err(|e| DataError::io(dir, e))?.path();
        if matches!(p.extension().and_then(|e| e.to_str()), Some("mcap" | "db3")) {
            found.push(p);
        }
    }
    found.sort();
    match found.len() {
        1 => Ok(found.remove(0)),
        0 => Err(DataError::invalid(
            dir,
            "a rosbag2 folder without a .mcap or .db3 storage file",
        )),
        n => Err(DataError::invalid(
            dir,
            format!(
                "{n} storage files ({}): bags split into several files are not supported yet; give one file",
                found
                    .iter()
                    .filter_map(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        )),
    }
}

/// Opens a recording by what it is: a rosbag2 folder, `.mcap`, `.db3` or a
/// ROS 1 `.bag` (checked by the file's magic bytes, not only its name).
pub fn open_bag(path: &Path) -> Result<Box<dyn Bag>> {
    let file = if path.is_dir() {
        storage_file(path)?
    } else {
        path.to_path_buf()
    };
    let mut head = [0u8; 16];
    let n = {
        use std::io::Read;
        let mut f = std::fs::File::open(&file).map_err(|e| DataError::io(&file, e))?;
        let mut n = 0;
        while n < head.len() {
            match f.read(&mut head[n..]) {
                Ok(0) => break,
                Ok(k) => n += k,
                Err(e) => return Err(DataError::io(&file, e)),
            }
        }
        n
    };
    let head = &head[..n];
    if head.starts_with(mcap::MAGIC) {
        Ok(Box::new(mcap::open(&file)?))
    } else if head.starts_with(b"SQLite format 3\0") {
        Ok(Box::new(db3::Db3Bag::open(&file)?))
    } else if head.starts_with(bag1::MAGIC) {
        Ok(Box::new(bag1::open(&file)?))
    } else {
        Err(DataError::invalid(
            &file,
            "not a recording: expected an MCAP file (\\x89MCAP0\\r\\n), a rosbag2 SQLite3 database or a ROS 1 bag (#ROSBAG V2.0)",
        ))
    }
}

/// ROS 1's `pkg/Type` as ROS 2's `pkg/msg/Type`.
pub fn ros2_type(t: &str) -> String {
    match t.split_once('/') {
        Some((pkg, name)) if !name.contains('/') => format!("{pkg}/msg/{name}"),
        _ => t.to_string(),
    }
}

/// Reads `len` bytes at `offset` of an open file.
pub(crate) fn read_at(
    f: &std::sync::Mutex<std::fs::File>,
    path: &Path,
    offset: u64,
    len: u64,
) -> Result<Vec<u8>> {
    use std::io::{Read, Seek, SeekFrom};
    let mut f = f.lock().unwrap_or_else(|p| p.into_inner());
    f.seek(SeekFrom::Start(offset))
        .map_err(|e| DataError::io(path, e))?;
    let mut buf = vec![0u8; len as usize];
    f.read_exact(&mut buf).map_err(|e| {
        DataError::invalid(
            path,
            format!("{len} bytes at byte {offset}: {e} (the file changed since it was opened?)"),
        )
    })?;
    Ok(buf)
}

/// The most a decompressed chunk may hold (a declared size above this is
/// refused before any allocation).
pub const MAX_CHUNK_BYTES: u64 = 1 << 30;

/// A chunk of a chunked format (MCAP, ROS 1): where its compressed bytes
/// are in the file, how they are compressed and how many they make.
pub(crate) struct Chunk {
    pub offset: u64,
    pub len: u64,
    pub compression: String,
    pub size: u64,
}

/// An open chunked file: its chunks and the last one decompressed, and the
/// reading of a message wherever it is.
pub(crate) struct ChunkedFile {
    pub path: PathBuf,
    pub file: std::sync::Mutex<std::fs::File>,
    pub chunks: Vec<Chunk>,
    pub cache: ChunkCache,
}

impl ChunkedFile {
    pub fn open(path: &Path, chunks: Vec<Chunk>) -> Result<Self> {
        let file = std::fs::File::open(path).map_err(|e| DataError::io(path, e))?;
        Ok(ChunkedFile {
            path: path.to_path_buf(),
            file: std::sync::Mutex::new(file),
            chunks,
            cache: ChunkCache::default(),
        })
    }

    /// At most `n` bytes of the message at `loc`.
    pub fn read(&self, loc: Loc, n: u64) -> Result<Vec<u8>> {
        match loc {
            Loc::File { offset, len } => read_at(&self.file, &self.path, offset, len.min(n)),
            Loc::Chunk { chunk, offset, len } => {
                let c = self
                    .chunks
                    .get(chunk as usize)
                    .ok_or_else(|| DataError::invalid(&self.path, format!("no chunk {chunk}")))?;
                let b = self.cache.get(chunk, || {
                    let data = read_at(&self.file, &self.path, c.offset, c.len)?;
                    decompress(
                        &self.path,
                        &format!("chunk at byte {}", c.offset),
                        &c.compression,
                        &data,
                        c.size,
                    )
                })?;
                let (o, l) = (offset as usize, len.min(n) as usize);
                b.get(o..o + l).map(|s| s.to_vec()).ok_or_else(|| {
                    DataError::invalid(&self.path, format!("chunk {chunk}: message past its end"))
                })
            }
            Loc::Row(_) => Err(DataError::invalid(&self.path, "not a SQLite3 bag")),
        }
    }
}

/// A chunked recording's index (MCAP or ROS 1, `format` says which).
pub struct ChunkedBag {
    pub(crate) format: &'static str,
    pub(crate) data: ChunkedFile,
    pub(crate) connections: Vec<Connection>,
    pub(crate) messages: Vec<MsgRef>,
    pub(crate) notes: Vec<String>,
}

impl Bag for ChunkedBag {
    fn path(&self) -> &Path {
        &self.data.path
    }
    fn format(&self) -> &'static str {
        self.format
    }
    fn connections(&self) -> &[Connection] {
        &self.connections
    }
    fn messages(&self) -> &[MsgRef] {
        &self.messages
    }
    fn read_prefix(&self, m: &MsgRef, n: u64) -> Result<Vec<u8>> {
        self.data.read(m.loc, n)
    }
    fn notes(&self) -> &[String] {
        &self.notes
    }
}

/// One decompressed chunk kept for the next message read from it.
#[derive(Default)]
pub(crate) struct ChunkCache(std::sync::Mutex<Option<(u32, std::sync::Arc<Vec<u8>>)>>);

impl ChunkCache {
    pub(crate) fn get(
        &self,
        chunk: u32,
        load: impl FnOnce() -> Result<Vec<u8>>,
    ) -> Result<std::sync::Arc<Vec<u8>>> {
        let mut g = self.0.lock().unwrap_or_else(|p| p.into_inner());
        if let Some((c, bytes)) = g.as_ref() {
            if *c == chunk {
                return Ok(bytes.clone());
            }
        }
        let bytes = std::sync::Arc::new(load()?);
        *g = Some((chunk, bytes.clone()));
        Ok(bytes)
    }
}

/// Decompresses a chunk's bytes, checking the declared size.
pub(crate) fn decompress(
    path: &Path,
    what: &str,
    compression: &str,
    data: &[u8],
    size: u64,
) -> Result<Vec<u8>> {
    use std::io::Read;
    if size > MAX_CHUNK_BYTES {
        return Err(DataError::invalid(
            path,
            format!("{what}: declares {size} decompressed bytes, more than the {MAX_CHUNK_BYTES} a chunk may hold"),
        ));
    }
    // Grown as the data decompresses: a corrupt size is not allocated up front.
    let mut out = Vec::with_capacity(size.min(data.len() as u64 * 8 + 4096) as usize);
    let limit = size + 1;
    let res = match compression {
        "" | "none" => {
            out.extend_from_slice(data);
            Ok(())
        }
        "zstd" => ruzstd::decoding::StreamingDecoder::new(data)
            .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidData, e.to_string()))
            .and_then(|d| d.take(limit).read_to_end(&mut out).map(|_| ())),
        "lz4" => lz4_flex::frame::FrameDecoder::new(data)
            .take(limit)
            .read_to_end(&mut out)
            .map(|_| ()),
        "bz2" => bzip2::read::BzDecoder::new(data)
            .take(limit)
            .read_to_end(&mut out)
            .map(|_| ()),
        other => {
            return Err(DataError::invalid(
                path,
                format!("{what}: compression {other:?}; expected none, zstd, lz4 or bz2"),
            ))
        }
    };
    res.map_err(|e| DataError::invalid(path, format!("{what}: {compression} data: {e}")))?;
    if out.len() as u64 != size {
        return Err(DataError::invalid(
            path,
            format!(
                "{what}: decompressed to {} bytes where {size} were declared",
                out.len()
            ),
        ));
    }
    Ok(out)
}
