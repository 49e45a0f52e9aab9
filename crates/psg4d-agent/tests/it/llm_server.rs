//! The scripted and hostile chat-completions peers the LLM tests run
//! against, and the robot loop they drive.

use psg4d_agent::{
    run, ActionList, ActionOut, AgentConfig, LlmClient, LlmConfig, Message, Planner,
};
use psg4d_core::SceneGraph4D;
use serde_json::{json, Value};
use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// One scripted answer: delay, HTTP status, body.
pub(crate) type Reply = (u64, u16, String);

pub(crate) fn completion(content: &str) -> String {
    json!({"id": "x", "object": "chat.completion", "choices": [{"index": 0, "message": {"role": "assistant", "content": content}, "finish_reason": "stop"}]}).to_string()
}

/// Requests a server saw: headers and JSON body.
pub(crate) type Seen = Arc<Mutex<Vec<(String, Value)>>>;

/// A scripted peer on `ip`: accepts connections one at a time and hands
/// each to `handle`. It stops after `conns` connections, when `finish` is
/// called, or after 20 s, so its thread always ends; `finish` joins it and
/// returns how many connections it accepted.
pub(crate) struct Peer {
    pub(crate) addr: SocketAddr,
    pub(crate) stop: Arc<AtomicBool>,
    pub(crate) thread: JoinHandle<usize>,
}

impl Peer {
    pub(crate) fn start<F>(ip: &str, conns: usize, mut handle: F) -> Peer
    where
        F: FnMut(usize, TcpStream) + Send + 'static,
    {
        let listener = TcpListener::bind((ip, 0)).unwrap();
        listener.set_nonblocking(true).unwrap();
        let addr = listener.local_addr().unwrap();
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let thread = std::thread::spawn(move || {
            let give_up = Instant::now() + Duration::from_secs(20);
            let mut k = 0;
            while k < conns && !flag.load(Ordering::SeqCst) && Instant::now() < give_up {
                match listener.accept() {
                    Ok((s, _)) => {
                        s.set_nonblocking(false).unwrap();
                        s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
                        s.set_write_timeout(Some(Duration::from_secs(5))).unwrap();
                        handle(k, s);
                        k += 1;
                    }
                    Err(_) => std::thread::sleep(Duration::from_millis(2)),
                }
            }
            k
        });
        Peer { addr, stop, thread }
    }

    pub(crate) fn url(&self, scheme: &str) -> String {
        format!("{scheme}://{}/v1", self.addr)
    }

    pub(crate) fn finish(self) -> usize {
        self.stop.store(true, Ordering::SeqCst);
        self.thread.join().expect("the peer thread ended cleanly")
    }
}

/// Reads one request: the header lines and the JSON body.
pub(crate) fn read_request(s: &TcpStream) -> (String, Value) {
    let mut reader = BufReader::new(s);
    let mut head = String::new();
    let mut len = 0usize;
    loop {
        let mut line = String::new();
        if reader.read_line(&mut line).unwrap_or(0) == 0 || line == "\r\n" {
            break;
        }
        if let Some(v) = line.to_ascii_lowercase().strip_prefix("content-length:") {
            len = v.trim().parse().unwrap_or(0);
        }
        head.push_str(&line);
    }
    let mut buf = vec![0u8; len];
    let _ = reader.read_exact(&mut buf);
    (head, serde_json::from_slice(&buf).unwrap_or(Value::Null))
}

/// Writes `total` bytes of `a` in 64 KiB pieces (as chunks when
/// `chunked`) until all are out or the client stops reading; returns how
/// many went out. Nothing near `total` is ever held in memory.
pub(crate) fn pour(s: &mut TcpStream, total: usize, chunked: bool) -> usize {
    let chunk = vec![b'a'; 64 * 1024];
    let mut sent = 0;
    while sent < total {
        let n = chunk.len().min(total - sent);
        let ok = if chunked {
            write!(s, "{n:x}\r\n")
                .and_then(|_| s.write_all(&chunk[..n]))
                .and_then(|_| s.write_all(b"\r\n"))
        } else {
            s.write_all(&chunk[..n])
        };
        if ok.is_err() {
            break;
        }
        sent += n;
    }
    sent
}

/// One byte every 100 ms, forever: until the client hangs up (or 20 s).
pub(crate) fn drip(s: &mut TcpStream, byte: u8) -> usize {
    let mut n = 0;
    while n < 200 && s.write_all(&[byte]).is_ok() {
        n += 1;
        std::thread::sleep(Duration::from_millis(100));
    }
    n
}

/// A deflate bit writer (least significant bit first).
pub(crate) struct Bits {
    pub(crate) out: Vec<u8>,
    pub(crate) acc: u64,
    pub(crate) n: u32,
}

impl Bits {
    pub(crate) fn put(&mut self, v: u64, len: u32) {
        self.acc |= v << self.n;
        self.n += len;
        while self.n >= 8 {
            self.out.push(self.acc as u8);
            self.acc >>= 8;
            self.n -= 8;
        }
    }
    /// A Huffman code goes out most significant bit first.
    pub(crate) fn code(&mut self, code: u32, len: u32) {
        let rev = (0..len).fold(0, |r, i| r | ((code >> i) & 1) << (len - 1 - i));
        self.put(rev as u64, len)
    }
}

/// A gzip member whose one fixed-Huffman deflate block is the literal `a`
/// then `matches` copies of <length 258, distance 1>: 13 bits for every
/// 258 bytes it inflates to.
pub(crate) fn gzip_bomb(matches: usize) -> Vec<u8> {
    let mut b = Bits {
        out: vec![0x1f, 0x8b, 8, 0, 0, 0, 0, 0, 0, 0xff],
        acc: 0,
        n: 0,
    };
    b.put(1, 1);
    b.put(1, 2);
    b.code(0x30 + b'a' as u32, 8);
    for _ in 0..matches {
        b.code(0b1100_0101, 8);
        b.code(0, 5);
    }
    if b.n > 0 {
        b.out.push(b.acc as u8);
    }
    b.out
}

/// Writes a complete response with a `Content-Length`.
pub(crate) fn respond(s: &mut TcpStream, status: u16, extra: &str, body: &[u8]) {
    let _ = write!(
        s,
        "HTTP/1.1 {status} X\r\nContent-Type: application/json\r\n{extra}Content-Length: {}\r\nConnection: close\r\n\r\n",
        body.len()
    );
    let _ = s.write_all(body);
}

/// Serves the replies in order, one per connection; returns the server
/// and the requests it saw.
pub(crate) fn server(replies: Vec<Reply>) -> (Peer, Seen) {
    let seen: Seen = Arc::new(Mutex::new(Vec::new()));
    let log = seen.clone();
    let peer = Peer::start("127.0.0.1", replies.len(), move |k, mut s| {
        let req = read_request(&s);
        log.lock().unwrap().push(req);
        let (delay, status, body) = &replies[k];
        std::thread::sleep(Duration::from_millis(*delay));
        respond(&mut s, *status, "", body.as_bytes());
    });
    (peer, seen)
}

/// A client with a short back-off.
pub(crate) fn client(url: &str, timeout_ms: u64, retries: u32) -> LlmClient {
    let mut cfg = LlmConfig::new(url, "scripted");
    cfg.timeout = Duration::from_millis(timeout_ms);
    cfg.retries = retries;
    cfg.backoff = Duration::from_millis(10);
    cfg.api_key_env = "PSG4D_TEST_SECRET_KEY".into();
    LlmClient::new(cfg)
}

pub(crate) fn hi() -> Vec<Message> {
    vec![Message::new("user", "hi")]
}

pub(crate) struct Outcome {
    pub(crate) outs: Vec<ActionOut>,
    pub(crate) transcript: Vec<Value>,
    pub(crate) seen: Vec<(String, Value)>,
}

/// Runs the robot over `g` against the server at `url`; checks that it
/// emitted exactly one listed action per window, on present entities.
pub(crate) fn robot(
    g: &SceneGraph4D,
    url: &str,
    timeout_ms: u64,
    window: f64,
) -> (Vec<ActionOut>, Vec<Value>) {
    let client = client(url, timeout_ms, 1);
    let actions = ActionList::default_list();
    let planner = Planner::default_rules(&actions).unwrap();
    let agent = AgentConfig {
        window,
        ..AgentConfig::default()
    };
    let mut transcript = Vec::new();
    let mut emitted = Vec::new();
    let outs = run(
        g,
        2.0,
        &agent,
        &actions,
        &planner,
        Some(&client),
        &mut |o| {
            emitted.push(o.clone());
            Ok(())
        },
        &mut |v| transcript.push(v),
        &mut |_| {},
    )
    .unwrap();
    assert_eq!(outs, emitted);
    assert_eq!(
        outs.len(),
        psg4d_agent::windows(g.num_frames, 2.0, window).len()
    );
    // Whatever happened, only listed actions on present entities go out.
    for o in &outs {
        let a = actions.get(&o.action).expect("a listed action");
        match o.target_id {
            Some(id) => assert!(g.entity(id).is_some() && a.target == psg4d_agent::Target::Entity),
            None => assert_eq!(a.target, psg4d_agent::Target::None),
        }
    }
    (outs, transcript)
}

pub(crate) fn play(replies: Vec<Reply>, timeout_ms: u64) -> Outcome {
    play_on(&crate::common::demo_graph(), 60.0, replies, timeout_ms)
}

pub(crate) fn play_on(
    g: &SceneGraph4D,
    window: f64,
    replies: Vec<Reply>,
    timeout_ms: u64,
) -> Outcome {
    let (peer, seen) = server(replies);
    let (outs, transcript) = robot(g, &peer.url("http"), timeout_ms, window);
    peer.finish();
    let seen = seen.lock().unwrap().clone();
    Outcome {
        outs,
        transcript,
        seen,
    }
}

pub(crate) fn ok(content: &str) -> Reply {
    (0, 200, completion(content))
}
