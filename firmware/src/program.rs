//! What every board bin runs, in order, and how it reports.
//!
//! [`run`] does the smoke run ([`smoke::run`]), then, when the build
//! embedded a camera [`fixture`], the [`flight`] program (the frame loop on
//! the scripted frames with the shipped weights), then, when it embedded an
//! implicit-pose scene, the [`implicit`] network on it, and prints the
//! lines of [`report`] for each. A bin only supplies its output stream, its
//! instruction counter and the buffers (its statics), so both boards run
//! the same sequence.

use core::fmt::Write;

use crate::flight::{self, FlightBuffers, Scenes};
use crate::implicit::{self, ImplicitBuffers, Scene};
use crate::{fixture, report, smoke};

/// Runs the smoke network and, with a fixture, the flight program and the
/// implicit-pose network, counting each with `counter` and printing the
/// report to `out`. `buffers` and `implicit_buffers` are `None` when the
/// bin could not get them (already taken), which is a failure only when
/// there is a fixture to run.
///
/// Returns whether every run succeeded (every scripted frame had its
/// expected outcome) and the whole report was printed.
pub fn run<W: Write>(
    out: &mut W,
    board: &str,
    buffers: Option<FlightBuffers<'_>>,
    implicit_buffers: Option<ImplicitBuffers<'_>>,
    mut counter: impl FnMut() -> u64,
) -> bool {
    let start = counter();
    let smoke = smoke::run();
    let instructions = counter().saturating_sub(start);
    let mut pass = smoke.is_ok();
    let smoke_printed = report::write_smoke(out, board, &smoke, instructions);

    let flight_printed = if !fixture::is_present() {
        report::write_vipe_absent(out)
    } else {
        match (buffers, flight::shipped_blobs()) {
            (Some(buffers), Some(blobs)) => {
                let scenes = Scenes { visible: fixture::VISIBLE_FRAMES, infrared: fixture::INFRARED_SEGMENTS };
                pass &= flight::run(out, scenes, blobs, buffers, &mut counter);
                Ok(())
            }
            (None, _) => {
                pass = false;
                writeln!(out, "error=flight: buffers already taken")
            }
            (_, None) => {
                pass = false;
                writeln!(out, "error=flight: no shipped weights")
            }
        }
    };

    let implicit_printed = match fixture::IMPLICIT_SCENE {
        [] => report::write_implicit_absent(out),
        bytes => {
            let ok = run_implicit(out, bytes, implicit_buffers, &mut counter);
            pass &= ok.unwrap_or(false);
            ok.map(|_| ())
        }
    };

    let printed = smoke_printed.and(flight_printed).and(implicit_printed).and(report::write_result(out, pass));
    pass && printed.is_ok()
}

/// The implicit-pose network on the scene file `bytes` with the shipped
/// blob (and the shipped detector, if there is one): validation, then one
/// run, each counted, and their lines. Returns
/// whether it ran (a failure is an `error=implicit:` line).
fn run_implicit<W: Write>(
    out: &mut W,
    bytes: &[u8],
    buffers: Option<ImplicitBuffers<'_>>,
    counter: &mut impl FnMut() -> u64,
) -> Result<bool, core::fmt::Error> {
    let scene = match Scene::parse(bytes) {
        Ok(scene) => scene,
        Err(e) => return writeln!(out, "error=implicit: {e}").map(|()| false),
    };
    let Some(entry) = orbpose_weights::find(implicit::BLOB) else {
        return writeln!(out, "error=implicit: no shipped {}", implicit::BLOB).map(|()| false);
    };
    let Some(buffers) = buffers else {
        return writeln!(out, "error=implicit: buffers already taken").map(|()| false);
    };
    let start = counter();
    let model = match implicit::validate(entry.bytes, buffers.arena.as_mut_slice()) {
        Ok(model) => model,
        Err(e) => return writeln!(out, "error=implicit: {e}").map(|()| false),
    };
    // The detector, when one ships, shares the arena: validated after the
    // pose network, whose validation leaves nothing the run needs there.
    let detector = match orbpose_weights::find(implicit::DETECTOR_BLOB) {
        Some(d) => match implicit::validate_detector(d.bytes, buffers.arena.as_mut_slice()) {
            Ok(detector) => Some(detector),
            Err(e) => return writeln!(out, "error=implicit: detector: {e}").map(|()| false),
        },
        None => None,
    };
    writeln!(out, "implicit.validate_instructions={}", counter().saturating_sub(start))?;
    let crops = orbpose_core::model::implicit::CROPS;
    let result = implicit::run(detector.as_ref(), &model, &scene, crops, buffers, counter);
    report::write_implicit(out, &result)?;
    Ok(result.is_ok())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::string::String;

    #[test]
    fn without_fixture_vipe_is_absent() {
        if fixture::is_present() || !fixture::IMPLICIT_SCENE.is_empty() {
            return; // built with ORBPOSE_VIPE_FIXTURE: the QEMU tests cover that case.
        }
        let mut text = String::new();
        let mut ticks = 0;
        let pass = run(&mut text, "host", None, None, || {
            ticks += 100;
            ticks
        });
        assert!(pass, "{text}");
        assert!(text.starts_with("board=host\noutput="), "{text}");
        assert!(text.ends_with("instructions=100\nvipe=absent\nimplicit=absent\nresult=pass\n"), "{text}");
    }
}
