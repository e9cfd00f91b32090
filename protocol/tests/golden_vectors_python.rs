//! The golden vectors decoded by an independent implementation: `independent_decode.py` beside
//! this file, with Python's `spacepackets` (CCSDS primary header), `cobs` (framing), `crcmod`
//! (CRC-16/CCITT-FALSE), `hmac` (the telecommand tag) and a postcard decoder of its own, none of
//! which shares code with this crate. It only reads `tests/vectors/`; it never writes them.
//!
//! The test makes its own venv under cargo's target tmpdir (kept between runs) and installs the
//! pinned packages from PyPI with pip. It skips, loudly, only when there is no `python3`, no
//! `venv` module or pip cannot reach PyPI.

use std::path::{Path, PathBuf};
use std::process::Command;

/// The packages the decoder imports, pinned.
const PACKAGES: [&str; 3] = ["spacepackets==0.32.0", "cobs==1.2.2", "crcmod==1.7"];

fn skip(why: &str) {
    eprintln!(
        "\n!!!!!!!!\nSKIPPED golden_vectors_python: {why}\nthe golden vectors were NOT checked by the independent decoder\n!!!!!!!!\n"
    );
}

fn venv_python(venv: &Path) -> PathBuf {
    venv.join("bin").join("python")
}

fn has_packages(python: &Path) -> bool {
    Command::new(python)
        .args(["-c", "import spacepackets, cobs.cobs, crcmod.predefined"])
        .output()
        .is_ok_and(|o| o.status.success())
}

/// A python with the packages installed, or why there is none.
fn python_with_packages() -> Result<PathBuf, String> {
    let venv = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("golden-vectors-venv");
    let python = venv_python(&venv);
    if has_packages(&python) {
        return Ok(python);
    }
    let made = Command::new("python3")
        .args(["-m", "venv", "--clear"])
        .arg(&venv)
        .output()
        .map_err(|e| format!("no python3 ({e})"))?;
    if !made.status.success() {
        return Err(format!(
            "python3 -m venv failed: {}",
            String::from_utf8_lossy(&made.stderr).trim()
        ));
    }
    let pip = Command::new(&python)
        .args([
            "-m",
            "pip",
            "install",
            "--quiet",
            "--disable-pip-version-check",
        ])
        .args(PACKAGES)
        .output()
        .map_err(|e| format!("cannot run pip ({e})"))?;
    if !pip.status.success() {
        return Err(format!(
            "pip could not install {PACKAGES:?} (is PyPI reachable?): {}",
            String::from_utf8_lossy(&pip.stderr).trim()
        ));
    }
    Ok(python)
}

#[test]
fn golden_vectors_agree_with_an_independent_python_decoder() {
    let here = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests");
    let vectors = here.join("vectors");
    let expected = std::fs::read_dir(&vectors)
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .unwrap()
                .path()
                .extension()
                .is_some_and(|x| x == "json")
        })
        .count();
    assert!(
        expected >= 20,
        "only {expected} vectors in {}",
        vectors.display()
    );
    let python = match python_with_packages() {
        Ok(p) => p,
        Err(why) => return skip(&why),
    };
    let out = Command::new(&python)
        .arg(here.join("independent_decode.py"))
        .arg(&vectors)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    eprintln!("{stdout}{}", String::from_utf8_lossy(&out.stderr));
    assert!(
        out.status.success(),
        "the independent decoder disagrees with a golden vector:\n{stdout}"
    );
    assert!(
        stdout.contains(&format!("checked {expected} vectors")),
        "the decoder did not check all {expected} vectors:\n{stdout}"
    );
}
