//! The part of the cost map one lattice search may use, below both the search ([`super::search`])
//! and the tables it reads ([`super::region_costs`]).

use super::cost_map::TravelCostMap;

/// The part of the cost map a search may use: a window and an optional mask inside it.
#[derive(Debug, Clone)]
pub struct SearchRegion {
    /// First column of the window.
    pub col0: usize,
    /// First row of the window.
    pub row0: usize,
    /// Window columns.
    pub width: usize,
    /// Window rows.
    pub height: usize,
    /// Cells of the window the search may enter (row-major over the window); `None` = all.
    pub allowed: Option<Vec<bool>>,
}

impl SearchRegion {
    /// The whole map.
    pub fn whole(map: &TravelCostMap) -> Self {
        Self {
            col0: 0,
            row0: 0,
            width: map.grid().width,
            height: map.grid().height,
            allowed: None,
        }
    }

    /// The bounding window of a map-sized mask, with the mask cut to it; `None` if it is empty.
    pub fn from_mask(map: &TravelCostMap, mask: &[bool]) -> Option<Self> {
        let w = map.grid().width;
        let (mut c0, mut c1, mut r0, mut r1) = (usize::MAX, 0, usize::MAX, 0);
        for (i, _) in mask.iter().enumerate().filter(|(_, m)| **m) {
            let (c, r) = (i % w, i / w);
            (c0, c1, r0, r1) = (c0.min(c), c1.max(c), r0.min(r), r1.max(r));
        }
        if c0 == usize::MAX {
            return None;
        }
        let (width, height) = (c1 - c0 + 1, r1 - r0 + 1);
        let mut allowed = vec![false; width * height];
        for r in 0..height {
            for c in 0..width {
                allowed[r * width + c] = mask[(r + r0) * w + c + c0];
            }
        }
        Some(Self {
            col0: c0,
            row0: r0,
            width,
            height,
            allowed: Some(allowed),
        })
    }

    /// Window index of map cell (col, row), if the search may enter it.
    #[inline]
    pub fn cell(&self, col: i64, row: i64) -> Option<usize> {
        let (c, r) = (col - self.col0 as i64, row - self.row0 as i64);
        if c < 0 || r < 0 || c >= self.width as i64 || r >= self.height as i64 {
            return None;
        }
        let i = r as usize * self.width + c as usize;
        match &self.allowed {
            Some(a) if !a[i] => None,
            _ => Some(i),
        }
    }

    /// Number of cells the search may enter.
    pub fn cell_count(&self) -> usize {
        match &self.allowed {
            Some(a) => a.iter().filter(|x| **x).count(),
            None => self.width * self.height,
        }
    }
}
