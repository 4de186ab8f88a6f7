//! Helpers shared by the integration tests: running the independent checkers.

use printmesh::mesh::LabeledMesh;
use serde_json::Value;
use std::path::Path;
use std::process::Command;

pub const NPM_HINT: &str = "install Node.js (>= 18) and run `npm ci` at the repository root";

/// Runs a checker script and returns its stdout; any failure, including a missing interpreter
/// or package, fails the test with what to install.
pub fn run_tool(program: &str, args: &[&str], hint: &str) -> String {
    let root = env!("CARGO_MANIFEST_DIR");
    let output = match Command::new(program).args(args).current_dir(root).output() {
        Ok(output) => output,
        Err(e) => panic!("cannot run `{program}` ({e}): {hint}"),
    };
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        output.status.success(),
        "`{program} {}` failed ({}): {stderr}\n{hint}",
        args.join(" "),
        output.status
    );
    String::from_utf8(output.stdout).expect("UTF-8 output")
}

pub fn run_json(program: &str, args: &[&str], hint: &str) -> Value {
    let out = run_tool(program, args, hint);
    serde_json::from_str(&out)
        .unwrap_or_else(|e| panic!("`{program}` printed no JSON ({e}): {out}"))
}

pub fn path_str(p: &Path) -> &str {
    p.to_str().expect("UTF-8 temporary path")
}

/// Validates a GLB with the Khronos glTF-Validator: zero errors and warnings, one draw call
/// per non-empty class, every triangle counted.
pub fn check_gltf(name: &str, mesh: &LabeledMesh, glb: &Path) {
    let report = run_json(
        "node",
        &["tests/tools/validate_gltf.mjs", path_str(glb)],
        NPM_HINT,
    );
    let messages = &report["messages"];
    assert_eq!(
        report["numErrors"], 0,
        "{name}: glTF-Validator errors: {messages:#}"
    );
    assert_eq!(
        report["numWarnings"], 0,
        "{name}: glTF-Validator warnings: {messages:#}"
    );
    let info = &report["info"];
    assert_eq!(
        info["totalTriangleCount"],
        mesh.num_faces(),
        "{name}: {info:#}"
    );
    let non_empty = mesh.faces_per_class().iter().filter(|&&n| n > 0).count();
    assert_eq!(
        info["drawCallCount"], non_empty,
        "{name}: one draw call per class: {info:#}"
    );
    eprintln!(
        "{name}.glb: glTF-Validator {}: {} errors, {} warnings, {} infos, {} hints",
        report["validatorVersion"],
        report["numErrors"],
        report["numWarnings"],
        report["numInfos"],
        report["numHints"]
    );
}

/// burn's flex device has one random generator per process, which `device.seed(..)` resets:
/// since all integration tests share one process, a test whose result depends on a seeded
/// initialisation (training, resume) holds this lock exclusively, and every test that draws
/// from the generator (initialising a network) holds it shared.
static BURN_RNG: std::sync::RwLock<()> = std::sync::RwLock::new(());

/// Shared hold of [`BURN_RNG`]: this test draws random numbers from burn but needs no seed.
pub fn burn_rng_shared() -> std::sync::RwLockReadGuard<'static, ()> {
    BURN_RNG.read().unwrap_or_else(|e| e.into_inner())
}

/// Exclusive hold of [`BURN_RNG`]: no other test draws from burn's generator meanwhile.
pub fn burn_rng_exclusive() -> std::sync::RwLockWriteGuard<'static, ()> {
    BURN_RNG.write().unwrap_or_else(|e| e.into_inner())
}
