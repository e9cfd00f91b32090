//! The minimal ground of the tests and the loop that runs it against a lander.

use super::*;

/// A minimal ground station: authenticates telecommands, decodes telemetry, reassembles images.
pub struct Ground {
    pub creator: TelecommandCreator,
    /// The bytes of the key the creator signs with (kept to continue above the lander's floor).
    pub key: [u8; protocol::KEY_LEN],
    /// One telemetry gate per key used so far (the lander's telemetry follows its key in use).
    pub telemetry_gates: Vec<([u8; protocol::KEY_LEN], TelemetryVerifier)>,
    /// Telemetry packets refused: forged, replayed or too old.
    pub telemetry_refused: Vec<protocol::Error>,
    pub deframer: Deframer,
    pub telemetry: Vec<Telemetry>,
    pub receptions: HashMap<u32, (ImageReception, Vec<u8>)>,
    pub images: HashMap<u32, (protocol::ImageManifest, Vec<u8>)>,
    /// Probability of dropping a frame in each direction, and of flipping one bit in a frame.
    pub loss: f64,
    pub bit_error: f64,
    pub rng: Rng,
    pub frames_lost: u32,
}

impl Ground {
    pub fn new() -> Self {
        Self {
            creator: TelecommandCreator::new(AuthKey::test_key(), 1),
            key: TEST_KEY_BYTES,
            telemetry_gates: vec![(
                TEST_KEY_BYTES,
                TelemetryVerifier::new(AuthKey::test_key().telemetry_key()),
            )],
            telemetry_refused: Vec::new(),
            deframer: Deframer::new(),
            telemetry: Vec::new(),
            receptions: HashMap::new(),
            images: HashMap::new(),
            loss: 0.0,
            bit_error: 0.0,
            rng: Rng(12345),
            frames_lost: 0,
        }
    }

    /// Signs from now on with the key `bytes`, continuing the counter, and accepts telemetry
    /// under its telemetry key too.
    pub fn use_key(&mut self, bytes: [u8; protocol::KEY_LEN]) {
        let counter = self.creator.next_counter().unwrap();
        self.creator = TelecommandCreator::new(AuthKey::new(bytes), counter);
        self.key = bytes;
        if !self.telemetry_gates.iter().any(|(k, _)| *k == bytes) {
            let gate = TelemetryVerifier::new(AuthKey::new(bytes).telemetry_key());
            self.telemetry_gates.push((bytes, gate));
        }
    }

    /// Checks a telemetry packet's tag and freshness under the keys used so far.
    pub fn verify_telemetry(&mut self, packet: &[u8]) -> Result<Telemetry, protocol::Error> {
        let mut refusal = protocol::Error::BadTag;
        for (_, gate) in &mut self.telemetry_gates {
            match gate.verify(packet) {
                Ok((_, tm)) => return Ok(tm),
                Err(protocol::Error::BadTag) => {}
                Err(e) => refusal = e,
            }
        }
        Err(refusal)
    }

    /// Encodes, authenticates and frames a telecommand.
    pub fn frame(&mut self, tc: &Telecommand, now: Instant) -> Vec<u8> {
        let mut packet = [0u8; protocol::MTU];
        let n = self
            .creator
            .emit(
                protocol::MissionTime::from_micros(now.micros),
                tc,
                &mut packet,
            )
            .unwrap();
        let mut framed = vec![0u8; protocol::MAX_FRAME_LEN];
        let m = frame_packet(&packet[..n], &mut framed).unwrap();
        framed.truncate(m);
        framed
    }

    /// Sends a telecommand over the (possibly lossy) uplink.
    pub fn send(&mut self, link: &mut MockLink, tc: &Telecommand, now: Instant) {
        let mut framed = self.frame(tc, now);
        if self.rng.uniform() < self.loss {
            self.frames_lost += 1;
            return;
        }
        self.corrupt(&mut framed);
        link.up.extend(framed);
    }

    fn corrupt(&mut self, frame: &mut [u8]) {
        if self.rng.uniform() < self.bit_error && frame.len() > 2 {
            let i = (self.rng.next_u64() as usize) % (frame.len() - 1);
            frame[i] ^= 1 << (self.rng.next_u64() % 8);
        }
    }

    /// Takes the downlinked bytes (with loss and bit errors per frame) and reacts: stores
    /// chunks, acknowledges complete images, asks for missing chunks when an image is
    /// announced again.
    pub fn receive(&mut self, link: &mut MockLink, now: Instant) {
        let bytes = std::mem::take(&mut link.down);
        link.credit = link.credit_per_poll;
        let mut frames: Vec<Vec<u8>> = Vec::new();
        let mut current = Vec::new();
        for b in bytes {
            current.push(b);
            if b == 0 {
                frames.push(std::mem::take(&mut current));
            }
        }
        link.down = current; // a part-frame waits for the rest
        let mut packets = Vec::new();
        for mut f in frames {
            if self.rng.uniform() < self.loss {
                self.frames_lost += 1;
                continue;
            }
            self.corrupt(&mut f);
            self.deframer.feed(&f, |e| {
                if let DeframeEvent::Frame(p) = e {
                    packets.push(p.to_vec());
                }
            });
        }
        for p in packets {
            let tm = match self.verify_telemetry(&p) {
                Ok(tm) => tm,
                Err(e) => {
                    self.telemetry_refused.push(e);
                    continue;
                }
            };
            self.react(&tm, link, now);
            self.telemetry.push(tm);
        }
    }

    fn react(&mut self, tm: &Telemetry, link: &mut MockLink, now: Instant) {
        match tm {
            // After a reset the lander refuses counters up to its persisted ceiling, which
            // housekeeping reports: continue above it.
            Telemetry::Housekeeping(h)
                if self
                    .creator
                    .next_counter()
                    .is_some_and(|next| next <= h.last_command_counter) =>
            {
                self.creator =
                    TelecommandCreator::new(AuthKey::new(self.key), h.last_command_counter + 1);
            }
            Telemetry::ImageManifest(m) => {
                if self.images.contains_key(&m.image_id) {
                    self.send(
                        link,
                        &Telecommand::AcknowledgeImage {
                            image_id: m.image_id,
                        },
                        now,
                    );
                    return;
                }
                if let Some((rx, _)) = self.receptions.get(&m.image_id) {
                    // Announced again: the lander is waiting, so ask for what is missing.
                    let request = rx.retransmission_request();
                    self.send(link, &Telecommand::RequestRetransmission(request), now);
                    return;
                }
                let rx = ImageReception::new(*m).unwrap();
                self.receptions
                    .insert(m.image_id, (rx, vec![0u8; m.byte_len as usize]));
            }
            Telemetry::ImageChunk(c) => {
                let Some((rx, buf)) = self.receptions.get_mut(&c.image_id) else {
                    return;
                };
                let Ok(true) = rx.accept(c, buf) else { return };
                if let Ok(bytes) = rx.finish(buf) {
                    let manifest = *rx.manifest();
                    let bytes = bytes.to_vec();
                    self.receptions.remove(&c.image_id);
                    self.images.insert(c.image_id, (manifest, bytes));
                    self.send(
                        link,
                        &Telecommand::AcknowledgeImage {
                            image_id: c.image_id,
                        },
                        now,
                    );
                }
            }
            _ => {}
        }
    }

    pub fn acks(&self) -> Vec<protocol::CommandAck> {
        self.telemetry
            .iter()
            .filter_map(|t| match t {
                Telemetry::CommandAck(a) => Some(*a),
                _ => None,
            })
            .collect()
    }

    pub fn events(&self) -> Vec<protocol::Event> {
        self.telemetry
            .iter()
            .filter_map(|t| match t {
                Telemetry::Event(e) => Some(e.clone()),
                _ => None,
            })
            .collect()
    }

    pub fn fixes(&self) -> Vec<protocol::PoseFix> {
        self.telemetry
            .iter()
            .filter_map(|t| match t {
                Telemetry::PoseFix(f) => Some(*f),
                _ => None,
            })
            .collect()
    }
}

/// Runs lander and ground for `polls` steps of `step_ms`, or until `done` says so.
pub fn run(
    lander: &mut Lander<'_>,
    hw: &mut Hw,
    world: &Shared,
    ground: &mut Ground,
    step_ms: u64,
    polls: usize,
    mut done: impl FnMut(&Lander<'_>, &Ground) -> bool,
) -> usize {
    for i in 0..polls {
        let now = world.borrow().now;
        lander.poll(hw, now);
        ground.receive(&mut hw.link, now);
        if done(lander, ground) {
            return i;
        }
        let mut w = world.borrow_mut();
        w.now = w.now + hal::Duration::from_millis(step_ms);
    }
    polls
}
