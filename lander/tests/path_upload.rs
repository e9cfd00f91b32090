//! Path upload is idempotent (issue 16, item 7): the ground sends a chunk again, with a fresh
//! counter, when its acknowledgement was lost, by then often after the next chunks. Whatever
//! the position of the lost acknowledgement, the copy is accepted, changes nothing, and the path
//! executes whole; a chunk with other content under the same id and index is a clear NAK.

mod common;

use common::*;
use hal::Instant;
use lander::Lander;
use protocol::{
    AuthKey, CommandStatus, PathChunk, PlanarPose, RejectReason, Telecommand, Telemetry,
};

const CHUNKS: u16 = 4;
const POSES_PER_CHUNK: usize = 3;

fn chunk(index: u16, shift_m: f32) -> Telecommand {
    let poses = (0..POSES_PER_CHUNK)
        .map(|i| {
            let n = usize::from(index) * POSES_PER_CHUNK + i;
            PlanarPose {
                x: 5.0 + 0.1 * n as f32 + shift_m,
                y: 0.0,
                heading: 0.0,
            }
        })
        .collect();
    Telecommand::UploadPathChunk(PathChunk {
        path_id: 7,
        chunk_index: index,
        total_chunks: CHUNKS,
        poses,
    })
}

/// Sends `tc` and returns its acknowledgement's status.
fn send(
    lander: &mut Lander<'_>,
    hw: &mut Hw,
    world: &Shared,
    ground: &mut Ground,
    tc: &Telecommand,
) -> CommandStatus {
    let counter = ground.creator.next_counter().unwrap();
    let now = world.borrow().now;
    ground.send(&mut hw.link, tc, now);
    run(lander, hw, world, ground, 10, 1, |_, _| false);
    let answer = ground
        .acks()
        .into_iter()
        .find(|a| a.counter == counter && a.status != CommandStatus::Completed);
    answer
        .unwrap_or_else(|| panic!("no answer to {}", tc.name()))
        .status
}

fn total_poses_executed(ground: &Ground) -> Option<u16> {
    ground.telemetry.iter().find_map(|t| match t {
        Telemetry::PathProgress(p) => Some(p.total_poses),
        _ => None,
    })
}

#[test]
fn lost_ack_on_every_chunk_position_resends_an_accepted_duplicate() {
    for lost in 0..CHUNKS {
        let (world, mut hw, mut ground) = rover_at_5_m(TINY_FORMAT, 10_000_000, 1 << 20);
        let mut scratch = vec![0u16; 4 * 64 * 48];
        let now = Instant::from_micros(0);
        let mut lander = Lander::boot(config(), AuthKey::test_key(), &mut scratch, &mut hw, now);
        let calibration = Telecommand::SetCalibration(calibration_of(&true_head(), TINY_FORMAT));
        let w = &world;
        assert_eq!(
            send(&mut lander, &mut hw, w, &mut ground, &calibration),
            CommandStatus::Accepted
        );
        for index in 0..CHUNKS {
            let status = send(&mut lander, &mut hw, w, &mut ground, &chunk(index, 0.0));
            assert_eq!(status, CommandStatus::Accepted, "chunk {index}");
            // The copy of the chunk whose ack was lost comes after the next chunk (or last).
            let resend_now = lost + 1 == index || (lost == index && index + 1 == CHUNKS);
            if resend_now {
                let status = send(&mut lander, &mut hw, w, &mut ground, &chunk(lost, 0.0));
                assert_eq!(status, CommandStatus::Accepted, "copy of chunk {lost}");
            }
        }
        // A copy with other poses is refused, and the upload keeps the first content.
        let conflicting = chunk(lost, 0.05);
        assert_eq!(
            send(&mut lander, &mut hw, w, &mut ground, &conflicting),
            CommandStatus::Rejected(RejectReason::PathConflict),
            "lost ack of chunk {lost}"
        );
        let execute = Telecommand::ExecutePath { path_id: 7 };
        assert_eq!(
            send(&mut lander, &mut hw, w, &mut ground, &execute),
            CommandStatus::Accepted,
            "lost ack of chunk {lost}"
        );
        // The abort reports the running path's length in poses.
        let abort = Telecommand::Abort;
        assert_eq!(
            send(&mut lander, &mut hw, w, &mut ground, &abort),
            CommandStatus::Accepted
        );
        let total = usize::from(CHUNKS) * POSES_PER_CHUNK;
        assert_eq!(total_poses_executed(&ground), Some(total as u16));
    }
}
