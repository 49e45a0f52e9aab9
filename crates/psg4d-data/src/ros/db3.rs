//! rosbag2's SQLite3 storage (the default before Iron): a `topics` table
//! (id, name, type, serialization format) and a `messages` table (id,
//! topic id, timestamp, CDR data). Opened read-only; the index holds row
//! ids, and a message's bytes are read when asked for.

use super::{Bag, Connection, Loc, MsgRef};
use crate::error::{DataError, Result};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// A SQLite3 bag's index.
pub struct Db3Bag {
    path: PathBuf,
    db: std::sync::Mutex<rusqlite::Connection>,
    connections: Vec<Connection>,
    messages: Vec<MsgRef>,
    notes: Vec<String>,
}

impl Db3Bag {
    pub fn open(path: &Path) -> Result<Self> {
        let bad = |what: &str, e: rusqlite::Error| {
            DataError::invalid(
                path,
                format!("{what}: {e} (not a rosbag2 SQLite3 bag, or a damaged one)"),
            )
        };
        let db = rusqlite::Connection::open_with_flags(
            path,
            rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY | rusqlite::OpenFlags::SQLITE_OPEN_NO_MUTEX,
        )
        .map_err(|e| bad("opening", e))?;
        let mut connections = Vec::new();
        let mut ids = HashMap::new();
        {
            let mut st = db
                .prepare("SELECT id, name, type, serialization_format FROM topics ORDER BY id")
                .map_err(|e| bad("table topics", e))?;
            let rows = st
                .query_map([], |r| {
                    Ok((
                        r.get::<_, i64>(0)?,
                        r.get::<_, String>(1)?,
                        r.get::<_, String>(2)?,
                        r.get::<_, String>(3)?,
                    ))
                })
                .map_err(|e| bad("table topics", e))?;
            for row in rows {
                let (id, name, ty, ser) = row.map_err(|e| bad("table topics", e))?;
                ids.insert(id, connections.len());
                connections.push(Connection::new(&name, &ty, &ser));
            }
        }
        let mut messages = Vec::new();
        let mut orphans = 0usize;
        {
            let mut st = db
                .prepare("SELECT id, topic_id, timestamp FROM messages ORDER BY id")
                .map_err(|e| bad("table messages", e))?;
            let rows = st
                .query_map([], |r| {
                    Ok((
                        r.get::<_, i64>(0)?,
                        r.get::<_, i64>(1)?,
                        r.get::<_, i64>(2)?,
                    ))
                })
                .map_err(|e| bad("table messages", e))?;
            for row in rows {
                let (id, topic, t) = row.map_err(|e| bad("table messages", e))?;
                match ids.get(&topic) {
                    Some(&conn) => messages.push(MsgRef {
                        conn,
                        log_time: t.max(0) as u64,
                        loc: Loc::Row(id),
                        header_stamp: None,
                    }),
                    None => orphans += 1,
                }
            }
        }
        let mut notes = Vec::new();
        if orphans > 0 {
            notes.push(format!(
                "{orphans} messages name a topic id the topics table does not have; they are left out"
            ));
        }
        Ok(Db3Bag {
            path: path.to_path_buf(),
            db: std::sync::Mutex::new(db),
            connections,
            messages,
            notes,
        })
    }
}

impl Bag for Db3Bag {
    fn path(&self) -> &Path {
        &self.path
    }
    fn format(&self) -> &'static str {
        "rosbag2 sqlite3"
    }
    fn connections(&self) -> &[Connection] {
        &self.connections
    }
    fn messages(&self) -> &[MsgRef] {
        &self.messages
    }
    fn read_prefix(&self, m: &MsgRef, n: u64) -> Result<Vec<u8>> {
        let Loc::Row(id) = m.loc else {
            return Err(DataError::invalid(&self.path, "not a row of this bag"));
        };
        let db = self.db.lock().unwrap_or_else(|p| p.into_inner());
        let n = i64::try_from(n).unwrap_or(i64::MAX);
        db.query_row(
            "SELECT substr(data, 1, ?2) FROM messages WHERE id = ?1",
            rusqlite::params![id, n],
            |r| r.get::<_, Vec<u8>>(0),
        )
        .map_err(|e| DataError::invalid(&self.path, format!("message row {id}: {e}")))
    }
    fn notes(&self) -> &[String] {
        &self.notes
    }
}
