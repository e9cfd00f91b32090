//! The mission archive against its promises: chunks reassemble to the exact bytes, the CRC guards
//! completion, a reopened archive resumes where it stopped, and telecommand counters never repeat.

use rand::{Rng, SeedableRng};
use station::archive::{
    Archive, ArchiveError, ArchiveTable, ChunkOutcome, CommandStatus, CompletionOutcome, Direction,
    ImageManifestRecord, ImageState, PacketRecord,
};

fn crc32(bytes: &[u8]) -> u32 {
    crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC).checksum(bytes)
}

fn manifest(image_id: u32, bytes: &[u8], chunk_len: u32) -> ImageManifestRecord {
    let byte_len = bytes.len() as u32;
    ImageManifestRecord {
        image_id,
        pair_id: image_id / 2,
        camera: "left".into(),
        ring: Some(1),
        segment: Some(2),
        pan_rad: 0.25,
        tilt_rad: 0.5,
        pan_commanded_rad: 0.25,
        tilt_commanded_rad: 0.5,
        mission_time_s: 12.5,
        width: 64,
        height: 32,
        bits: 8,
        codec: "raw".into(),
        byte_len,
        crc32: crc32(bytes),
        chunk_count: byte_len.div_ceil(chunk_len),
        chunk_len,
        manifest: serde_json::json!({"image_id": image_id}),
    }
}

fn random_bytes(n: usize, seed: u64) -> Vec<u8> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    (0..n).map(|_| rng.r#gen()).collect()
}

fn chunk(bytes: &[u8], chunk_len: usize, index: usize) -> &[u8] {
    let start = index * chunk_len;
    &bytes[start..(start + chunk_len).min(bytes.len())]
}

#[test]
fn chunks_in_any_order_reassemble_to_identical_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let mut archive = Archive::open(dir.path()).unwrap();
    let bytes = random_bytes(10_000, 1);
    let m = manifest(7, &bytes, 900);
    assert_eq!(
        archive.begin_image(&m).unwrap(),
        ImageState::Receiving {
            missing: (0..12).collect()
        }
    );
    // Reverse order, with a duplicate in the middle.
    for i in (0..12).rev() {
        let outcome = archive
            .store_chunk(7, i, chunk(&bytes, 900, i as usize))
            .unwrap();
        assert!(matches!(outcome, ChunkOutcome::Stored { .. }));
        if i == 5 {
            assert_eq!(
                archive.store_chunk(7, 5, chunk(&bytes, 900, 5)).unwrap(),
                ChunkOutcome::Duplicate
            );
        }
    }
    let CompletionOutcome::Complete(path) = archive.complete_image(7).unwrap() else {
        panic!("image should complete");
    };
    assert_eq!(std::fs::read(path).unwrap(), bytes);
    assert_eq!(
        archive.image(7).unwrap().unwrap().state,
        ImageState::Complete
    );
    assert_eq!(archive.count(ArchiveTable::ImageChunks).unwrap(), 0);
    assert_eq!(
        archive.store_chunk(7, 0, chunk(&bytes, 900, 0)).unwrap(),
        ChunkOutcome::AlreadyComplete
    );
}

#[test]
fn completion_reports_missing_chunks_then_crc_mismatch_restarts_transfer() {
    let dir = tempfile::tempdir().unwrap();
    let mut archive = Archive::open(dir.path()).unwrap();
    let bytes = random_bytes(3_000, 2);
    let m = manifest(1, &bytes, 1000);
    archive.begin_image(&m).unwrap();
    archive.store_chunk(1, 0, chunk(&bytes, 1000, 0)).unwrap();
    assert_eq!(
        archive.complete_image(1).unwrap(),
        CompletionOutcome::Missing(vec![1, 2])
    );
    // A chunk with a flipped bit that got past the packet CRC (say) must not complete the image.
    let mut bad = chunk(&bytes, 1000, 1).to_vec();
    bad[17] ^= 0x04;
    archive.store_chunk(1, 1, &bad).unwrap();
    archive.store_chunk(1, 2, chunk(&bytes, 1000, 2)).unwrap();
    let outcome = archive.complete_image(1).unwrap();
    assert!(
        matches!(outcome, CompletionOutcome::CrcMismatch { expected, .. } if expected == m.crc32)
    );
    let record = archive.image(1).unwrap().unwrap();
    assert_eq!(record.crc_failures, 1);
    assert_eq!(
        record.state,
        ImageState::Receiving {
            missing: vec![0, 1, 2]
        }
    );
    assert!(!archive.image_path(1).exists());
}

#[test]
fn rejects_chunk_of_wrong_length_or_index_and_conflicting_manifest() {
    let dir = tempfile::tempdir().unwrap();
    let mut archive = Archive::open(dir.path()).unwrap();
    let bytes = random_bytes(2_500, 3);
    let m = manifest(2, &bytes, 1000);
    archive.begin_image(&m).unwrap();
    assert!(matches!(
        archive.store_chunk(2, 3, &[0; 500]),
        Err(ArchiveError::BadChunk { index: 3, .. })
    ));
    assert!(matches!(
        archive.store_chunk(2, 2, &[0; 1000]),
        Err(ArchiveError::BadChunk { index: 2, .. })
    ));
    assert!(matches!(
        archive.store_chunk(99, 0, &[0; 10]),
        Err(ArchiveError::UnknownImage(99))
    ));
    let other = ImageManifestRecord {
        crc32: m.crc32 ^ 1,
        ..m.clone()
    };
    assert!(matches!(
        archive.begin_image(&other),
        Err(ArchiveError::ManifestConflict { what: "crc32", .. })
    ));
    // The same manifest again is fine and reports the state.
    assert!(matches!(
        archive.begin_image(&m).unwrap(),
        ImageState::Receiving { .. }
    ));
}

#[test]
fn reopened_archive_resumes_unfinished_transfer_and_keeps_acknowledged_images() {
    let dir = tempfile::tempdir().unwrap();
    let done = random_bytes(1_500, 4);
    let partial = random_bytes(4_000, 5);
    {
        let mut archive = Archive::open(dir.path()).unwrap();
        archive.begin_image(&manifest(10, &done, 512)).unwrap();
        for i in 0..3 {
            archive
                .store_chunk(10, i, chunk(&done, 512, i as usize))
                .unwrap();
        }
        assert!(matches!(
            archive.complete_image(10).unwrap(),
            CompletionOutcome::Complete(_)
        ));
        archive.mark_image_acknowledged(10).unwrap();
        archive.begin_image(&manifest(11, &partial, 512)).unwrap();
        for i in [0, 2, 5] {
            archive
                .store_chunk(11, i, chunk(&partial, 512, i as usize))
                .unwrap();
        }
        // Dropped without any shutdown step, as a killed process would leave it.
    }
    let mut archive = Archive::open(dir.path()).unwrap();
    let unfinished = archive.unfinished_images().unwrap();
    assert_eq!(unfinished.len(), 1);
    assert_eq!(
        unfinished[0].state,
        ImageState::Receiving {
            missing: vec![1, 3, 4, 6, 7]
        }
    );
    assert_eq!(
        archive.image(10).unwrap().unwrap().state,
        ImageState::Acknowledged
    );
    assert_eq!(archive.image_bytes(10).unwrap(), done);
    for i in [1, 3, 4, 6, 7] {
        archive
            .store_chunk(11, i, chunk(&partial, 512, i as usize))
            .unwrap();
    }
    assert!(matches!(
        archive.complete_image(11).unwrap(),
        CompletionOutcome::Complete(_)
    ));
    assert_eq!(archive.image_bytes(11).unwrap(), partial);
}

#[test]
fn command_counter_strictly_increases_across_reopen() {
    let dir = tempfile::tempdir().unwrap();
    let mut seen = Vec::new();
    for _ in 0..3 {
        let mut archive = Archive::open(dir.path()).unwrap();
        for _ in 0..4 {
            seen.push(archive.next_command_counter().unwrap());
        }
    }
    assert_eq!(seen, (1..=12).collect::<Vec<u32>>());
}

#[test]
fn command_counter_continues_above_the_landers_floor_after_its_reset() {
    let dir = tempfile::tempdir().unwrap();
    let mut archive = Archive::open(dir.path()).unwrap();
    for _ in 0..5 {
        archive.next_command_counter().unwrap();
    }
    // The lander reset and reports its persisted ceiling 69 (counter 5 + a window of 64).
    assert!(archive.raise_command_counter(69).unwrap());
    assert_eq!(archive.next_command_counter().unwrap(), 70);
    // Never lowered; a jump past MAX_COUNTER_RESYNC (a forged housekeeping) is ignored.
    assert!(!archive.raise_command_counter(10).unwrap());
    assert!(
        !archive
            .raise_command_counter(70 + station::archive::MAX_COUNTER_RESYNC + 1)
            .unwrap()
    );
    assert_eq!(archive.next_command_counter().unwrap(), 71);
}

#[test]
fn command_outcome_is_recorded_once_and_survives_reopen() {
    let dir = tempfile::tempdir().unwrap();
    {
        let mut archive = Archive::open(dir.path()).unwrap();
        let c = archive.next_command_counter().unwrap();
        archive
            .record_command_sent(c, "Ping", &serde_json::json!({"Ping": null}), &[1, 2, 3])
            .unwrap();
        archive.record_command_retry(c).unwrap();
        archive
            .record_command_outcome(c, CommandStatus::Accepted, None)
            .unwrap();
        // A late duplicate NAK must not overwrite the first answer.
        archive
            .record_command_outcome(c, CommandStatus::Rejected, Some("replayed"))
            .unwrap();
    }
    let archive = Archive::open(dir.path()).unwrap();
    let commands = archive.commands().unwrap();
    assert_eq!(commands.len(), 1);
    assert_eq!(commands[0].status, CommandStatus::Accepted);
    assert_eq!(commands[0].attempts, 2);
    assert_eq!(commands[0].raw, vec![1, 2, 3]);
}

#[test]
fn sequence_gaps_are_counted_per_apid_with_wraparound() {
    let dir = tempfile::tempdir().unwrap();
    let mut archive = Archive::open(dir.path()).unwrap();
    let mut lost = 0;
    for seq in [16_380u16, 16_381, 16_383, 0, 1, 5, 5, 4] {
        lost += archive.note_sequence(0x10, seq).unwrap();
    }
    // 16382 missing, then 2..=4 missing (4 arrives late and does not undo the count).
    assert_eq!(lost, 4);
    assert_eq!(archive.note_sequence(0x11, 9).unwrap(), 0);
    let stats = archive.sequence_stats(0x10).unwrap();
    assert_eq!((stats.received, stats.lost), (8, 4));
    assert_eq!(archive.count(ArchiveTable::SequenceGaps).unwrap(), 2);
}

#[test]
fn packets_telemetry_and_events_are_queryable() {
    let dir = tempfile::tempdir().unwrap();
    let archive = Archive::open(dir.path()).unwrap();
    let id = archive
        .record_packet(&PacketRecord {
            direction: Direction::Downlink,
            apid: Some(0x10),
            sequence_count: Some(3),
            kind: "Housekeeping",
            mission_time_s: Some(1.5),
            raw: &[9, 9, 9],
            error: None,
        })
        .unwrap();
    archive
        .record_telemetry(
            id,
            "Housekeeping",
            Some(1.5),
            &serde_json::json!({"mode": "Idle"}),
        )
        .unwrap();
    archive
        .record_event(
            Some(id),
            Some(1.5),
            "warning",
            "PanTiltStall",
            &serde_json::json!({}),
        )
        .unwrap();
    let hk = archive.telemetry_of_kind("Housekeeping").unwrap();
    assert_eq!(hk, vec![(Some(1.5), serde_json::json!({"mode": "Idle"}))]);
    let events = archive.events().unwrap();
    assert_eq!(events[0].0, "lander");
    assert_eq!(events[0].2, "PanTiltStall");
}

#[test]
fn newer_schema_version_is_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    drop(Archive::open(dir.path()).unwrap());
    let conn = rusqlite::Connection::open(dir.path().join("archive.sqlite")).unwrap();
    conn.execute(
        "UPDATE meta SET value = '99' WHERE key = 'schema_version'",
        [],
    )
    .unwrap();
    drop(conn);
    let err = Archive::open(dir.path()).err().unwrap().to_string();
    assert!(err.contains("schema version 99"), "{err}");
}

fn store_whole(archive: &mut Archive, m: &ImageManifestRecord, bytes: &[u8]) {
    archive.begin_image(m).unwrap();
    for i in 0..m.chunk_count {
        archive
            .store_chunk(
                m.image_id,
                i,
                chunk(bytes, m.chunk_len as usize, i as usize),
            )
            .unwrap();
    }
    assert!(matches!(
        archive.complete_image(m.image_id).unwrap(),
        CompletionOutcome::Complete(_)
    ));
}

#[test]
fn exported_survey_loads_with_pixels_identical_to_what_the_lander_encoded() {
    use station::archive::{SurveyGeometry, export_survey};
    let dir = tempfile::tempdir().unwrap();
    let mut archive = Archive::open(&dir.path().join("archive")).unwrap();
    let (w, h) = (48usize, 40usize);
    let mut originals = Vec::new();
    for pair in 0..2u32 {
        for (side, camera) in ["left", "right"].into_iter().enumerate() {
            let pixels: Vec<u16> = (0..w * h)
                .map(|i| ((i * 7 + pair as usize * 31 + side * 5) % 4096) as u16)
                .collect();
            let mut encoded = vec![0u8; protocol::codec::max_encoded_len(w, h, 12)];
            let n = protocol::codec::encode(&pixels, w, h, 12, &mut encoded).unwrap();
            encoded.truncate(n);
            let id = pair * 2 + side as u32;
            let m = ImageManifestRecord {
                camera: camera.into(),
                pair_id: pair,
                ring: Some(pair),
                segment: Some(3),
                width: w as u32,
                height: h as u32,
                bits: 12,
                codec: "Lossless".into(),
                ..manifest(id, &encoded, 200)
            };
            store_whole(&mut archive, &m, &encoded);
            originals.push(pixels);
        }
    }
    // A lone left image of a third pair is not a pair and is left out.
    let lone = random_bytes(w * h, 9);
    let m = ImageManifestRecord {
        pair_id: 7,
        width: w as u32,
        height: h as u32,
        codec: "Uncompressed".into(),
        ..manifest(20, &lone, 500)
    };
    store_whole(&mut archive, &m, &lone);
    let geometry = SurveyGeometry {
        camera: formats::head::CameraIntrinsics {
            width: w as u32,
            height: h as u32,
            fx: 100.0,
            fy: 100.0,
            cx: 23.5,
            cy: 19.5,
        },
        baseline_m: 0.5,
        head_height_m: 1.5,
    };
    let out = dir.path().join("survey");
    export_survey(&archive, &geometry, &out).unwrap();
    let survey = formats::survey::Survey::load(&out).unwrap();
    assert_eq!(survey.pairs().len(), 2);
    for (k, pair) in survey.pairs().iter().enumerate() {
        assert_eq!(pair.ring, k as u32);
        let (l, r) = survey.load_images(pair).unwrap();
        assert_eq!(l.pixels, originals[2 * k]);
        assert_eq!(r.pixels, originals[2 * k + 1]);
    }
}
