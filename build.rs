//! Records the git commit the crate is built from (`FIBERRS_GIT_COMMIT`, `FIBERRS_GIT_DIRTY`),
//! read by `fiberrs._core.build_info()`. Outside a git checkout (a wheel built from an sdist,
//! or no `git` on the PATH) the commit is `"unknown"` and `dirty` is `false`.

use std::path::Path;
use std::process::Command;

fn git(root: &Path, args: &[&str]) -> Option<String> {
    let out = Command::new("git")
        .arg("-C")
        .arg(root)
        .args(args)
        .output()
        .ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

fn main() {
    let root = std::path::PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").unwrap_or_default());
    let dot_git = root.join(".git");
    // Rebuild when the checked-out commit, the index or the Rust sources change.
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-changed=src");
    let mut commit = "unknown".to_string();
    let mut dirty = false;
    // Only this crate's own repository: an sdist unpacked inside another checkout must not
    // report that checkout's commit.
    if dot_git.exists() {
        for name in ["HEAD", "index", "packed-refs"] {
            println!("cargo:rerun-if-changed={}", dot_git.join(name).display());
        }
        if let Ok(head) = std::fs::read_to_string(dot_git.join("HEAD")) {
            if let Some(r) = head.trim().strip_prefix("ref: ") {
                println!("cargo:rerun-if-changed={}", dot_git.join(r).display());
            }
        }
        if let Some(c) = git(&root, &["rev-parse", "HEAD"]).filter(|c| !c.is_empty()) {
            commit = c;
            dirty = git(&root, &["status", "--porcelain", "--untracked-files=no"])
                .is_some_and(|s| !s.is_empty());
        }
    }
    println!("cargo:rustc-env=FIBERRS_GIT_COMMIT={commit}");
    println!("cargo:rustc-env=FIBERRS_GIT_DIRTY={dirty}");
}
