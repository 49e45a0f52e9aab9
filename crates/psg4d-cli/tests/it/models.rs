//! `psg4d demo` finds the shipped model at run time, from a binary copied
//! out of the build tree: `--model`, `PSG4D_MODELS`, a `models/` folder
//! beside the executable, then one under the working directory; and says
//! where it looked when none holds it.

use std::path::{Path, PathBuf};
use std::process::Command;

/// The built `psg4d` copied to `<root>/bin/psg4d`.
fn copied_binary(root: &Path) -> PathBuf {
    let bin = root.join("bin");
    std::fs::create_dir_all(&bin).unwrap();
    let exe = bin.join("psg4d");
    std::fs::copy(env!("CARGO_BIN_EXE_psg4d"), &exe).unwrap();
    exe
}

/// A folder that counts as the `demo` model (a `config.json`), though not
/// a loadable one: the demo names the folder it found, then fails to load it.
fn fake_model(models: &Path) {
    let dir = models.join("demo");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("config.json"), "{}").unwrap();
}

/// Runs the demo from `cwd` with `PSG4D_MODELS` set to `var` (or unset).
fn demo(exe: &Path, cwd: &Path, var: Option<&Path>, out: &Path) -> (i32, String, String) {
    let mut c = Command::new(exe);
    c.args(["demo", "--out"]).arg(out).current_dir(cwd);
    match var {
        Some(v) => c.env("PSG4D_MODELS", v),
        None => c.env_remove("PSG4D_MODELS"),
    };
    let o = c.output().unwrap();
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8(o.stdout).unwrap(),
        String::from_utf8(o.stderr).unwrap(),
    )
}

#[test]
fn the_demo_finds_its_model_at_run_time_or_says_where_it_looked() {
    let t = tempfile::tempdir().unwrap();
    let root = t.path().canonicalize().unwrap();
    let exe = copied_binary(&root);
    let elsewhere = root.join("elsewhere");
    std::fs::create_dir_all(&elsewhere).unwrap();
    let out = root.join("out");

    // Nowhere: every place looked at, and the three ways to fix it.
    let (code, stdout, stderr) = demo(&exe, &elsewhere, None, &out);
    assert_eq!(code, 2, "{stdout}{stderr}");
    assert_eq!(stdout, "");
    let want_head = format!(
        "error: the shipped model \"demo\" was not found; looked in\n  {}\n  {}\n",
        root.join("bin/models/demo").display(),
        root.join("models/demo").display()
    );
    assert!(stderr.starts_with(&want_head), "{stderr}");
    assert!(
        stderr.contains(&format!("  {}\n", elsewhere.join("models/demo").display())),
        "{stderr}"
    );
    assert!(stderr.ends_with("Pass --model DIR, set PSG4D_MODELS to the folder that holds demo/ (a checkout's models/), or copy that models/ folder beside the psg4d executable\n"), "{stderr}");
    assert!(!out.exists(), "nothing is written when no model is found");

    // PSG4D_MODELS naming a folder without the model is an error, not a
    // silent fall-through to the other places.
    let nowhere = root.join("nowhere");
    let (code, _, stderr) = demo(&exe, &elsewhere, Some(&nowhere), &out);
    assert_eq!(code, 2);
    assert_eq!(
        stderr,
        format!(
            "error: PSG4D_MODELS is set, but {} holds no model (no config.json): point PSG4D_MODELS at the folder that holds demo/ (a checkout's models/), or pass --model DIR\n",
            nowhere.join("demo").display()
        )
    );

    // Under the working directory: named as the user would type it.
    fake_model(&elsewhere.join("models"));
    let (code, stdout, stderr) = demo(&exe, &elsewhere, None, &out);
    assert_eq!(code, 2, "{stderr}");
    assert!(
        stdout.contains(
            "2. running the shipped PSG4DFormer (models/demo, found in the working directory)"
        ),
        "{stdout}"
    );
    assert!(
        stderr.starts_with("error: models/demo/config.json: format:"),
        "{stderr}"
    );

    // A folder above the working directory counts too.
    let deeper = elsewhere.join("a/b");
    std::fs::create_dir_all(&deeper).unwrap();
    let (_, stdout, _) = demo(&exe, &deeper, None, &out);
    assert!(
        stdout.contains(&format!(
            "2. running the shipped PSG4DFormer ({}, found in a folder above the working directory)",
            elsewhere.join("models/demo").display()
        )),
        "{stdout}"
    );

    // Beside the executable wins over the working directory.
    fake_model(&root.join("bin/models"));
    let (_, stdout, _) = demo(&exe, &elsewhere, None, &out);
    let beside = root.join("bin/models/demo");
    assert!(
        stdout.contains(&format!(
            "2. running the shipped PSG4DFormer ({}, found beside the executable)",
            beside.display()
        )),
        "{stdout}"
    );

    // PSG4D_MODELS wins over both.
    let store = root.join("store");
    fake_model(&store);
    let (_, stdout, _) = demo(&exe, &elsewhere, Some(&store), &out);
    assert!(
        stdout.contains(&format!(
            "2. running the shipped PSG4DFormer ({}, found through PSG4D_MODELS)",
            store.join("demo").display()
        )),
        "{stdout}"
    );

    // --model wins over everything, and is named as given.
    let given = root.join("given");
    fake_model(&given);
    let mut c = Command::new(&exe);
    let o = c
        .args(["demo", "--out"])
        .arg(&out)
        .arg("--model")
        .arg(given.join("demo"))
        .env("PSG4D_MODELS", &store)
        .current_dir(&elsewhere)
        .output()
        .unwrap();
    let stdout = String::from_utf8(o.stdout).unwrap();
    assert!(
        stdout.contains(&format!(
            "2. running the shipped PSG4DFormer ({}) on the RGB-D frames",
            given.join("demo").display()
        )),
        "{stdout}"
    );
}
