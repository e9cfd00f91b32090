//! A path uploaded in chunks (DESIGN section 4; issue 16, item 7).
//!
//! The ground sends a chunk again, with a fresh anti-replay counter, when its acknowledgement
//! was lost; so the upload must be idempotent: a chunk that was already stored and arrives again
//! with the same content is an accepted duplicate (it changes nothing, not even a resent chunk 0
//! or last chunk), and one with different content under the same path id and index is refused
//! as [`RejectReason::PathConflict`] (a new path needs a new id). Chunks are stored in order; a
//! chunk past the next expected one is [`RejectReason::PathIncomplete`].

use heapless::Vec;
use protocol::{MAX_PATH_POSES, PathChunk, PlanarPose, RejectReason};

/// Most chunks of one path: every chunk but an empty one carries at least one pose.
pub const MAX_PATH_CHUNKS: usize = MAX_PATH_POSES;

/// What an accepted chunk did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum ChunkOutcome {
    /// A new upload began with this chunk 0 (any earlier upload is dropped).
    Started,
    /// The next chunk was stored.
    Stored,
    /// The chunk was stored before with the same content: nothing changed.
    Duplicate,
}

/// The chunks of one path received so far, in order.
#[derive(Debug, Clone)]
pub struct PathUpload {
    path_id: u16,
    total_chunks: u16,
    /// End (exclusive) in `poses` of each stored chunk.
    chunk_ends: Vec<u16, MAX_PATH_CHUNKS>,
    poses: Vec<PlanarPose, MAX_PATH_POSES>,
}

impl PathUpload {
    /// The path's id.
    pub fn path_id(&self) -> u16 {
        self.path_id
    }

    /// The poses stored so far.
    pub fn poses(&self) -> &[PlanarPose] {
        &self.poses
    }

    /// The whole path, for execution.
    pub fn path(&self) -> Vec<PlanarPose, MAX_PATH_POSES> {
        self.poses.clone()
    }

    /// Whether every chunk has arrived.
    pub fn is_complete(&self) -> bool {
        self.chunk_ends.len() >= usize::from(self.total_chunks)
    }

    /// Checks `chunk` against `upload` (the one in progress, if any) and stores it. The poses
    /// must have been checked already (finite, within the site). Nothing changes unless the
    /// chunk is accepted.
    pub fn accept(
        upload: &mut Option<Self>,
        chunk: &PathChunk,
    ) -> Result<ChunkOutcome, RejectReason> {
        if chunk.total_chunks == 0
            || chunk.chunk_index >= chunk.total_chunks
            || usize::from(chunk.total_chunks) > MAX_PATH_CHUNKS
        {
            return Err(RejectReason::InvalidParameter);
        }
        match upload {
            Some(current) if current.path_id == chunk.path_id => current.add(chunk),
            _ if chunk.chunk_index == 0 => {
                let mut poses = Vec::new();
                poses
                    .extend_from_slice(&chunk.poses)
                    .map_err(|()| RejectReason::InvalidParameter)?;
                let mut chunk_ends = Vec::new();
                let _ = chunk_ends.push(poses.len() as u16);
                *upload = Some(Self {
                    path_id: chunk.path_id,
                    total_chunks: chunk.total_chunks,
                    chunk_ends,
                    poses,
                });
                Ok(ChunkOutcome::Started)
            }
            _ => Err(RejectReason::PathIncomplete),
        }
    }

    /// A chunk of this upload's path.
    fn add(&mut self, chunk: &PathChunk) -> Result<ChunkOutcome, RejectReason> {
        if chunk.total_chunks != self.total_chunks {
            return Err(RejectReason::PathConflict);
        }
        let index = usize::from(chunk.chunk_index);
        if let Some(stored) = self.stored_chunk(index) {
            return if same_poses(stored, &chunk.poses) {
                Ok(ChunkOutcome::Duplicate)
            } else {
                Err(RejectReason::PathConflict)
            };
        }
        if index != self.chunk_ends.len() {
            return Err(RejectReason::PathIncomplete);
        }
        if self.poses.len() + chunk.poses.len() > self.poses.capacity() {
            return Err(RejectReason::InvalidParameter);
        }
        let _ = self.poses.extend_from_slice(&chunk.poses);
        let _ = self.chunk_ends.push(self.poses.len() as u16);
        Ok(ChunkOutcome::Stored)
    }

    /// The poses of stored chunk `index`, if it is stored.
    fn stored_chunk(&self, index: usize) -> Option<&[PlanarPose]> {
        let end = usize::from(*self.chunk_ends.get(index)?);
        let start = match index.checked_sub(1) {
            Some(previous) => usize::from(*self.chunk_ends.get(previous)?),
            None => 0,
        };
        self.poses.get(start..end)
    }
}

/// Bit-for-bit equality (so a resent chunk is a duplicate only if it is the same bytes).
fn same_poses(a: &[PlanarPose], b: &[PlanarPose]) -> bool {
    a.len() == b.len()
        && a.iter().zip(b).all(|(p, q)| {
            p.x.to_bits() == q.x.to_bits()
                && p.y.to_bits() == q.y.to_bits()
                && p.heading.to_bits() == q.heading.to_bits()
        })
}

#[cfg(test)]
mod tests {
    extern crate std;

    use super::*;

    fn chunk(path_id: u16, index: u16, total: u16, xs: &[f32]) -> PathChunk {
        PathChunk {
            path_id,
            chunk_index: index,
            total_chunks: total,
            poses: xs
                .iter()
                .map(|&x| PlanarPose {
                    x,
                    y: 0.0,
                    heading: 0.0,
                })
                .collect(),
        }
    }

    #[test]
    fn resent_chunks_are_duplicates_and_changed_ones_conflict() {
        let mut upload = None;
        let c0 = chunk(3, 0, 3, &[1.0, 2.0]);
        let c1 = chunk(3, 1, 3, &[3.0]);
        let c2 = chunk(3, 2, 3, &[4.0, 5.0]);
        assert_eq!(
            PathUpload::accept(&mut upload, &c0),
            Ok(ChunkOutcome::Started)
        );
        assert_eq!(
            PathUpload::accept(&mut upload, &c0),
            Ok(ChunkOutcome::Duplicate)
        );
        assert_eq!(
            PathUpload::accept(&mut upload, &c1),
            Ok(ChunkOutcome::Stored)
        );
        assert_eq!(
            PathUpload::accept(&mut upload, &chunk(3, 0, 3, &[1.0, 2.5])),
            Err(RejectReason::PathConflict)
        );
        assert_eq!(
            PathUpload::accept(&mut upload, &chunk(3, 1, 4, &[3.0])),
            Err(RejectReason::PathConflict)
        );
        assert_eq!(
            PathUpload::accept(&mut upload, &c2),
            Ok(ChunkOutcome::Stored)
        );
        assert_eq!(
            PathUpload::accept(&mut upload, &c2),
            Ok(ChunkOutcome::Duplicate)
        );
        let u = upload.as_ref().unwrap();
        assert!(u.is_complete());
        let xs: std::vec::Vec<f32> = u.poses().iter().map(|p| p.x).collect();
        assert_eq!(xs, [1.0, 2.0, 3.0, 4.0, 5.0]);
        // A new path id starts over with its chunk 0.
        assert_eq!(
            PathUpload::accept(&mut upload, &chunk(4, 0, 1, &[9.0])),
            Ok(ChunkOutcome::Started)
        );
        assert_eq!(upload.as_ref().unwrap().path_id(), 4);
    }

    #[test]
    fn gaps_and_bad_indices_are_refused_without_change() {
        let mut upload = None;
        assert_eq!(
            PathUpload::accept(&mut upload, &chunk(3, 1, 2, &[1.0])),
            Err(RejectReason::PathIncomplete)
        );
        assert_eq!(
            PathUpload::accept(&mut upload, &chunk(3, 2, 2, &[1.0])),
            Err(RejectReason::InvalidParameter)
        );
        assert_eq!(
            PathUpload::accept(&mut upload, &chunk(3, 0, 0, &[])),
            Err(RejectReason::InvalidParameter)
        );
        PathUpload::accept(&mut upload, &chunk(3, 0, 3, &[1.0])).unwrap();
        assert_eq!(
            PathUpload::accept(&mut upload, &chunk(3, 2, 3, &[1.0])),
            Err(RejectReason::PathIncomplete)
        );
        assert_eq!(upload.as_ref().unwrap().poses().len(), 1);
    }
}
