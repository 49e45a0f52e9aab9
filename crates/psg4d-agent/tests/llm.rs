//! The agent against a real HTTP server on 127.0.0.1 speaking the
//! chat-completions API with scripted replies. Every case ends in a valid
//! action (the model's or the planner's); nothing invalid is emitted.

mod common;
use psg4d_agent::{run, ActionList, ActionOut, AgentConfig, LlmClient, LlmConfig, Planner};
use serde_json::{json, Value};
use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpListener;
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// One scripted answer: delay, HTTP status, body.
type Reply = (u64, u16, String);

fn completion(content: &str) -> String {
    json!({"id": "x", "object": "chat.completion", "choices": [{"index": 0, "message": {"role": "assistant", "content": content}, "finish_reason": "stop"}]}).to_string()
}

/// Serves the replies in order, one per connection; returns the base URL
/// and the requests seen (headers and body).
/// Requests a server saw: headers and JSON body.
type Seen = Arc<Mutex<Vec<(String, Value)>>>;

fn server(replies: Vec<Reply>) -> (String, Seen) {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let url = format!("http://{}/v1", listener.local_addr().unwrap());
    let seen = Arc::new(Mutex::new(Vec::new()));
    let log = seen.clone();
    std::thread::spawn(move || {
        for (delay, status, body) in replies {
            let Ok((stream, _)) = listener.accept() else {
                return;
            };
            let mut reader = BufReader::new(stream.try_clone().unwrap());
            let mut head = String::new();
            let mut len = 0usize;
            loop {
                let mut line = String::new();
                if reader.read_line(&mut line).unwrap_or(0) == 0 || line == "\r\n" {
                    break;
                }
                if let Some(v) = line.to_ascii_lowercase().strip_prefix("content-length:") {
                    len = v.trim().parse().unwrap();
                }
                head.push_str(&line);
            }
            let mut buf = vec![0u8; len];
            reader.read_exact(&mut buf).unwrap();
            log.lock()
                .unwrap()
                .push((head, serde_json::from_slice(&buf).unwrap_or(Value::Null)));
            std::thread::sleep(Duration::from_millis(delay));
            let mut s = stream;
            let _ = write!(s, "HTTP/1.1 {status} X\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}", body.len());
        }
    });
    (url, seen)
}

struct Outcome {
    outs: Vec<ActionOut>,
    transcript: Vec<Value>,
    seen: Vec<(String, Value)>,
}

fn play(replies: Vec<Reply>, timeout_ms: u64) -> Outcome {
    let g = common::demo_graph();
    let (url, seen) = server(replies);
    let mut cfg = LlmConfig::new(&url, "scripted");
    cfg.timeout = Duration::from_millis(timeout_ms);
    cfg.retries = 1;
    cfg.backoff = Duration::from_millis(10);
    cfg.api_key_env = "PSG4D_TEST_SECRET_KEY".into();
    let client = LlmClient::new(cfg);
    let actions = ActionList::default_list();
    let planner = Planner::default_rules(&actions).unwrap();
    let agent = AgentConfig {
        window: 60.0,
        ..AgentConfig::default()
    };
    let mut transcript = Vec::new();
    let mut emitted = Vec::new();
    let outs = run(
        &g,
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
    // Whatever happened, only listed actions on present entities go out.
    for o in &outs {
        let a = actions.get(&o.action).expect("a listed action");
        match o.target_id {
            Some(id) => assert!(g.entity(id).is_some() && a.target == psg4d_agent::Target::Entity),
            None => assert_eq!(a.target, psg4d_agent::Target::None),
        }
    }
    let seen = seen.lock().unwrap().clone();
    Outcome {
        outs,
        transcript,
        seen,
    }
}

fn ok(content: &str) -> Reply {
    (0, 200, completion(content))
}

#[test]
fn a_good_reply_is_emitted_and_the_key_stays_out_of_the_transcript() {
    std::env::set_var("PSG4D_TEST_SECRET_KEY", "sk-test-4d-secret");
    let r = play(
        vec![
            ok("The person dropped a bottle; you could pick it up."),
            ok("```json\n{\"action\": \"pick_up_litter\", \"target\": \"bottle-2\"}\n```"),
        ],
        2000,
    );
    let o = &r.outs[0];
    assert_eq!(
        (
            o.action.as_str(),
            o.target.as_deref(),
            o.target_id,
            o.source.as_str()
        ),
        ("pick_up_litter", Some("bottle-2"), Some(2), "llm")
    );
    assert_eq!(o.position, Some([2.4, -0.5]));
    // The paper's prompts went out, the key only as a header.
    let first = &r.seen[0].1["messages"];
    assert_eq!(first[0]["content"], psg4d_agent::OPENING);
    assert!(first[1]["content"].as_str().unwrap().starts_with(
        "In the past 60s, what I captured is: <from 0.0s to 20.5s, person-1 holding bottle-2>"
    ));
    assert!(
        r.seen[0]
            .0
            .contains("authorization: Bearer sk-test-4d-secret")
            || r.seen[0]
                .0
                .contains("Authorization: Bearer sk-test-4d-secret"),
        "{}",
        r.seen[0].0
    );
    let t = serde_json::to_string(&r.transcript).unwrap();
    assert!(!t.contains("sk-test-4d-secret"));
    assert_eq!(r.seen[0].1["model"], "scripted");
    std::env::remove_var("PSG4D_TEST_SECRET_KEY");
}

#[test]
fn malformed_json_twice_falls_back_to_the_planner() {
    let r = play(
        vec![
            ok("Pick it up."),
            ok("sure: {action: pick_up_litter"),
            ok("I would pick it up"),
        ],
        2000,
    );
    let o = &r.outs[0];
    assert_eq!(
        (o.action.as_str(), o.target_id, o.source.as_str()),
        ("pick_up_litter", Some(2), "planner")
    );
    assert_eq!(o.note.as_deref(), Some("model's choice rejected twice (the reply holds no JSON object; answer with {\"action\": ..., \"target\": ...}); offline planner chose"));
    // The retry told the model what was wrong.
    let retry = r.seen[2].1["messages"].as_array().unwrap().last().unwrap()["content"]
        .as_str()
        .unwrap()
        .to_string();
    assert!(
        retry.starts_with("That is not a valid choice: the reply holds no JSON object"),
        "{retry}"
    );
}

#[test]
fn an_action_outside_the_list_gets_one_retry() {
    let r = play(
        vec![
            ok("Celebrate."),
            ok("{\"action\": \"launch_fireworks\", \"target\": \"person-1\"}"),
            ok("{\"action\": \"do_nothing\", \"target\": null}"),
        ],
        2000,
    );
    let o = &r.outs[0];
    assert_eq!(
        (o.action.as_str(), o.target.clone(), o.source.as_str()),
        ("do_nothing", None, "llm")
    );
    let retry = r.seen[2].1["messages"].as_array().unwrap().last().unwrap()["content"]
        .as_str()
        .unwrap()
        .to_string();
    assert_eq!(retry, "That is not a valid choice: \"launch_fireworks\" is not an action of the list (pick_up_litter, talk_to_person, assist_fallen_person, fetch_object, do_nothing). Answer again with the JSON object only.");
}

#[test]
fn a_target_that_does_not_exist_is_refused() {
    let r = play(
        vec![
            ok("Bring cake."),
            ok("{\"action\": \"fetch_object\", \"target\": \"cake-9\"}"),
            ok("{\"action\": \"fetch_object\", \"target\": \"bottle-7\"}"),
        ],
        2000,
    );
    let o = &r.outs[0];
    assert_eq!(
        (o.action.as_str(), o.target_id, o.source.as_str()),
        ("pick_up_litter", Some(2), "planner")
    );
    assert!(o.note.as_deref().unwrap().contains("target \"bottle-7\" is not an entity in the current scene (person-1, bottle-2, floor-3)"), "{:?}", o.note);
}

#[test]
fn a_server_error_is_retried_then_succeeds() {
    let r = play(
        vec![
            (0, 500, "{\"error\": \"overloaded\"}".into()),
            ok("Pick up the bottle."),
            ok("{\"action\": \"pick_up_litter\", \"target\": \"bottle-2\"}"),
        ],
        2000,
    );
    assert_eq!(
        (r.outs[0].action.as_str(), r.outs[0].source.as_str()),
        ("pick_up_litter", "llm")
    );
    let statuses: Vec<Value> = r.transcript[0]["attempts"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a["status"].clone())
        .collect();
    assert_eq!(statuses, vec![json!(500), json!(200)]);
}

#[test]
fn a_reply_slower_than_the_timeout_falls_back() {
    let r = play(
        vec![
            (900, 200, completion("late")),
            (900, 200, completion("late again")),
        ],
        300,
    );
    let o = &r.outs[0];
    assert_eq!(
        (o.action.as_str(), o.source.as_str()),
        ("pick_up_litter", "planner")
    );
    assert!(
        o.note
            .as_deref()
            .unwrap()
            .starts_with("model unavailable (no reply within 300ms)"),
        "{:?}",
        o.note
    );
    assert_eq!(r.transcript[0]["attempts"].as_array().unwrap().len(), 2);
}
