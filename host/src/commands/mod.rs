//! The `orbpose` subcommands that have options of their own: argument
//! structs (clap) and what each runs. `main.rs` only dispatches.

pub mod eval;
pub mod implicit;
pub mod parity;
pub mod quantize;
pub mod results;
pub mod run;
pub mod tm;
pub mod train;

/// `Err` when `json` (a sidecar or manifest about to be written) already
/// holds a JSON object with `key`: the other kind of file, which the write
/// would destroy. A blob's manifest (`NAME.json`, with `sha256`) and a
/// checkpoint's training record (`NAME.json`, with `losses`) share their
/// name when the blob and the checkpoint share a stem and a folder.
pub(crate) fn refuse_to_overwrite(json: &std::path::Path, key: &str, kind: &str) -> Result<(), String> {
    let Ok(text) = std::fs::read_to_string(json) else { return Ok(()) };
    if serde_json::from_str::<serde_json::Value>(&text).is_ok_and(|v| v.get(key).is_some()) {
        return Err(format!(
            "{} is {kind}, which this command's own .json would overwrite: give --out another name \
             (e.g. NAME.int8.blob for a blob) or folder",
            json.display()
        ));
    }
    Ok(())
}
