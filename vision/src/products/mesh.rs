//! The textured terrain mesh as binary glTF 2.0 (`mesh.glb`), written by hand.
//!
//! # Geometry
//!
//! One vertex per (sub-sampled) grid node at the cell centre and height, metres. glTF is y-up
//! and right-handed, S is z-up: a point `(x, y, z)` of S is written as `(x, z, −y)` (a proper
//! rotation, so winding and handedness are kept; the glTF −z axis is S's +y, "north"). Each
//! 2 × 2 block of nodes gives two triangles split along its south-west–north-east diagonal,
//! counter-clockwise seen from above (front faces up); a triangle with an unseen (NaN) corner
//! is skipped, and only nodes some triangle uses become vertices. Normals come from the DEM's
//! Horn slopes; TEXCOORD_0 puts each node at its cell's centre in the orthophoto (one pixel per
//! cell, north-up, so `u = (col + ½)/W`, `v = (row + ½)/H`).
//!
//! # Decimation
//!
//! [`MeshOptions::max_vertices`] bounds the node count: the grid is sub-sampled with the smallest
//! stride `s` (every `s`-th column and row) for which the valid nodes fit. The texture stays the
//! full orthophoto.
//!
//! # File layout
//!
//! 12-byte header (`glTF`, version 2, total length), a JSON chunk padded with spaces to 4 bytes,
//! a BIN chunk padded with zeros holding, in order, POSITION, NORMAL, TEXCOORD_0 (f32), the
//! indices (u32) and the orthophoto as an 8-bit grey PNG (`image/png` buffer view), with one
//! sampler (linear, clamp), one texture and one material (base colour texture, metallic 0,
//! roughness 1).

use serde_json::json;

use super::hillshade::horn_slopes;
use super::{ProductError, check_size, encode_png_u8};
use formats::dem_raster::ElevationMap;
use formats::image::GreyImage;

/// `glTF` in little-endian.
pub const GLB_MAGIC: u32 = 0x4654_6C67;
/// The glTF container version.
pub const GLB_VERSION: u32 = 2;
/// Chunk type of the JSON chunk (`JSON`).
pub const CHUNK_JSON: u32 = 0x4E4F_534A;
/// Chunk type of the binary chunk (`BIN\0`).
pub const CHUNK_BIN: u32 = 0x004E_4942;
/// Default bound on mesh vertices: 1 M cells → a ~40 MB file at most.
pub const DEFAULT_MAX_VERTICES: usize = 1 << 20;

/// glTF enums.
const ARRAY_BUFFER: u32 = 34962;
const ELEMENT_ARRAY_BUFFER: u32 = 34963;
const FLOAT: u32 = 5126;
const UNSIGNED_INT: u32 = 5125;
const LINEAR: u32 = 9729;
const CLAMP_TO_EDGE: u32 = 33071;
const TRIANGLES: u32 = 4;

/// Options of [`glb_mesh`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeshOptions {
    /// Most grid nodes to use (the grid is sub-sampled to fit); at least 3.
    pub max_vertices: usize,
}

impl Default for MeshOptions {
    fn default() -> Self {
        Self {
            max_vertices: DEFAULT_MAX_VERTICES,
        }
    }
}

/// What a written mesh holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MeshStats {
    /// Vertices.
    pub vertices: usize,
    /// Triangles.
    pub triangles: usize,
    /// Grid sub-sampling stride used (1 = every cell).
    pub stride: usize,
    /// Total file size, bytes.
    pub bytes: usize,
}

/// The mesh of a DEM over its valid cells, textured with `ortho` (one pixel per cell), as the
/// bytes of a `.glb` file. [`ProductError::EmptyMesh`] when no triangle has three valid corners.
pub fn glb_mesh(
    dem: &ElevationMap,
    ortho: &GreyImage,
    options: &MeshOptions,
) -> Result<(Vec<u8>, MeshStats), ProductError> {
    let grid = *dem.grid();
    check_size("orthophoto", ortho, grid.width, grid.height)?;
    if options.max_vertices < 3 {
        return Err(ProductError::BadOption {
            name: "max_vertices",
            value: options.max_vertices as f64,
            why: "must be at least 3",
        });
    }
    let heights = dem.heights();
    let mut stride = 1usize;
    while nodes_at(grid.width, grid.height, stride, heights) > options.max_vertices {
        stride += 1;
    }
    let (nw, nh) = (grid.width.div_ceil(stride), grid.height.div_ceil(stride));
    let node_cell = |i: usize, j: usize| (i * stride, j * stride);
    let node_ok = |i: usize, j: usize| {
        let (c, r) = node_cell(i, j);
        heights[r * grid.width + c].is_finite()
    };
    // Triangles over node indices (j·nw + i), then compact to the used nodes.
    let mut tris: Vec<[usize; 3]> = Vec::new();
    for j in 0..nh.saturating_sub(1) {
        for i in 0..nw.saturating_sub(1) {
            let (p00, p10) = (j * nw + i, j * nw + i + 1);
            let (p01, p11) = ((j + 1) * nw + i, (j + 1) * nw + i + 1);
            let (v00, v10, v01, v11) = (
                node_ok(i, j),
                node_ok(i + 1, j),
                node_ok(i, j + 1),
                node_ok(i + 1, j + 1),
            );
            // Row j is north of row j + 1: p01 is south-west, p10 north-east.
            if v01 && v11 && v10 {
                tris.push([p01, p11, p10]);
            }
            if v01 && v10 && v00 {
                tris.push([p01, p10, p00]);
            }
        }
    }
    if tris.is_empty() {
        return Err(ProductError::EmptyMesh);
    }
    let mut vertex_of = vec![u32::MAX; nw * nh];
    let mut order = Vec::new();
    let mut indices = Vec::with_capacity(tris.len() * 3);
    for t in &tris {
        for &n in t {
            if vertex_of[n] == u32::MAX {
                vertex_of[n] = order.len() as u32;
                order.push(n);
            }
            indices.push(vertex_of[n]);
        }
    }
    let mut positions = Vec::with_capacity(order.len() * 3);
    let mut normals = Vec::with_capacity(order.len() * 3);
    let mut uvs = Vec::with_capacity(order.len() * 2);
    for &n in &order {
        let (col, row) = node_cell(n % nw, n / nw);
        let (x, y) = grid.cell_centre(col, row);
        let z = f64::from(heights[row * grid.width + col]);
        positions.extend([x as f32, z as f32, (-y) as f32]);
        let (dz_dx, dz_dy) = horn_slopes(heights, grid.width, grid.height, col, row, grid.cell_m);
        let norm = (dz_dx * dz_dx + dz_dy * dz_dy + 1.0).sqrt();
        // S normal (−dz/dx, −dz/dy, 1)/norm → glTF (x, z, −y).
        normals.extend([
            (-dz_dx / norm) as f32,
            (1.0 / norm) as f32,
            (dz_dy / norm) as f32,
        ]);
        uvs.extend([
            ((col as f64 + 0.5) / grid.width as f64) as f32,
            ((row as f64 + 0.5) / grid.height as f64) as f32,
        ]);
    }
    let png = encode_png_u8("orthophoto texture", ortho)?;
    let bytes = assemble(&positions, &normals, &uvs, &indices, &png)?;
    let stats = MeshStats {
        vertices: order.len(),
        triangles: tris.len(),
        stride,
        bytes: bytes.len(),
    };
    Ok((bytes, stats))
}

/// Valid grid nodes when every `stride`-th column and row is kept.
fn nodes_at(width: usize, height: usize, stride: usize, heights: &[f32]) -> usize {
    (0..height)
        .step_by(stride)
        .map(|r| {
            (0..width)
                .step_by(stride)
                .filter(|&c| heights[r * width + c].is_finite())
                .count()
        })
        .sum()
}

/// Per-component min and max of a flat array of `n`-vectors.
fn min_max(values: &[f32], n: usize) -> (Vec<f32>, Vec<f32>) {
    let mut lo = vec![f32::INFINITY; n];
    let mut hi = vec![f32::NEG_INFINITY; n];
    for v in values.chunks_exact(n) {
        for k in 0..n {
            lo[k] = lo[k].min(v[k]);
            hi[k] = hi[k].max(v[k]);
        }
    }
    (lo, hi)
}

fn push_f32(bin: &mut Vec<u8>, values: &[f32]) {
    for v in values {
        bin.extend_from_slice(&v.to_le_bytes());
    }
}

fn pad_to_4(bytes: &mut Vec<u8>, fill: u8) {
    while !bytes.len().is_multiple_of(4) {
        bytes.push(fill);
    }
}

/// Lays out the BIN chunk, the JSON describing it, and the GLB container.
fn assemble(
    positions: &[f32],
    normals: &[f32],
    uvs: &[f32],
    indices: &[u32],
    png: &[u8],
) -> Result<Vec<u8>, ProductError> {
    let vertices = positions.len() / 3;
    let mut bin = Vec::new();
    let mut views = Vec::new();
    let mut view = |bin: &mut Vec<u8>, start: usize, target: Option<u32>| {
        let mut v = json!({"buffer": 0, "byteOffset": start, "byteLength": bin.len() - start});
        if let Some(t) = target {
            v["target"] = json!(t);
        }
        views.push(v);
        pad_to_4(bin, 0);
    };
    let start = bin.len();
    push_f32(&mut bin, positions);
    view(&mut bin, start, Some(ARRAY_BUFFER));
    let start = bin.len();
    push_f32(&mut bin, normals);
    view(&mut bin, start, Some(ARRAY_BUFFER));
    let start = bin.len();
    push_f32(&mut bin, uvs);
    view(&mut bin, start, Some(ARRAY_BUFFER));
    let start = bin.len();
    for i in indices {
        bin.extend_from_slice(&i.to_le_bytes());
    }
    view(&mut bin, start, Some(ELEMENT_ARRAY_BUFFER));
    let start = bin.len();
    bin.extend_from_slice(png);
    view(&mut bin, start, None);

    let (pmin, pmax) = min_max(positions, 3);
    let (nmin, nmax) = min_max(normals, 3);
    let (tmin, tmax) = min_max(uvs, 2);
    let imax = indices.iter().copied().max().unwrap_or(0);
    let imin = indices.iter().copied().min().unwrap_or(0);
    let doc = json!({
        "asset": {"version": "2.0", "generator": "robust ground products"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0, "name": "site terrain (S x, z, -y)"}],
        "meshes": [{"name": "dem", "primitives": [{
            "attributes": {"POSITION": 0, "NORMAL": 1, "TEXCOORD_0": 2},
            "indices": 3, "material": 0, "mode": TRIANGLES
        }]}],
        "materials": [{
            "name": "orthophoto",
            "pbrMetallicRoughness": {
                "baseColorTexture": {"index": 0},
                "metallicFactor": 0.0,
                "roughnessFactor": 1.0
            }
        }],
        "textures": [{"sampler": 0, "source": 0}],
        "images": [{"bufferView": 4, "mimeType": "image/png"}],
        "samplers": [{"magFilter": LINEAR, "minFilter": LINEAR,
                      "wrapS": CLAMP_TO_EDGE, "wrapT": CLAMP_TO_EDGE}],
        "buffers": [{"byteLength": bin.len()}],
        "bufferViews": views,
        "accessors": [
            {"bufferView": 0, "componentType": FLOAT, "count": vertices, "type": "VEC3",
             "min": pmin, "max": pmax},
            {"bufferView": 1, "componentType": FLOAT, "count": vertices, "type": "VEC3",
             "min": nmin, "max": nmax},
            {"bufferView": 2, "componentType": FLOAT, "count": vertices, "type": "VEC2",
             "min": tmin, "max": tmax},
            {"bufferView": 3, "componentType": UNSIGNED_INT, "count": indices.len(),
             "type": "SCALAR", "min": [imin], "max": [imax]}
        ]
    });
    let mut json_bytes = serde_json::to_vec(&doc)?;
    pad_to_4(&mut json_bytes, b' ');
    let total = 12 + 8 + json_bytes.len() + 8 + bin.len();
    let mut out = Vec::with_capacity(total);
    for word in [GLB_MAGIC, GLB_VERSION, total as u32] {
        out.extend_from_slice(&word.to_le_bytes());
    }
    out.extend_from_slice(&(json_bytes.len() as u32).to_le_bytes());
    out.extend_from_slice(&CHUNK_JSON.to_le_bytes());
    out.extend_from_slice(&json_bytes);
    out.extend_from_slice(&(bin.len() as u32).to_le_bytes());
    out.extend_from_slice(&CHUNK_BIN.to_le_bytes());
    out.extend_from_slice(&bin);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use formats::dem_raster::GridGeometry;

    fn dem(width: usize, height: usize, nan: &[(usize, usize)]) -> ElevationMap {
        let grid = GridGeometry::new(-2.0, 1.0, 0.1, width, height).unwrap();
        let mut heights = Vec::new();
        for row in 0..height {
            for col in 0..width {
                let (x, y) = grid.cell_centre(col, row);
                heights.push((0.2 * x - 0.1 * y + 0.05 * (3.0 * x).sin()) as f32);
            }
        }
        for &(c, r) in nan {
            heights[r * width + c] = f32::NAN;
        }
        ElevationMap::new(grid, heights).unwrap()
    }

    fn ortho(dem: &ElevationMap) -> GreyImage {
        let g = dem.grid();
        let pixels = (0..g.len()).map(|i| (i * 37 % 256) as u16).collect();
        GreyImage::from_pixels(g.width, g.height, 8, pixels).unwrap()
    }

    fn u32_at(b: &[u8], at: usize) -> u32 {
        u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
    }

    /// Splits a GLB into (JSON, BIN), checking the container as the spec requires.
    fn parse(bytes: &[u8]) -> (serde_json::Value, Vec<u8>) {
        assert_eq!(u32_at(bytes, 0), GLB_MAGIC);
        assert_eq!(u32_at(bytes, 4), 2);
        assert_eq!(u32_at(bytes, 8) as usize, bytes.len());
        let json_len = u32_at(bytes, 12) as usize;
        assert_eq!(u32_at(bytes, 16), CHUNK_JSON);
        assert_eq!(json_len % 4, 0, "JSON chunk not 4-byte aligned");
        let json: serde_json::Value = serde_json::from_slice(&bytes[20..20 + json_len]).unwrap();
        let bin_at = 20 + json_len;
        let bin_len = u32_at(bytes, bin_at) as usize;
        assert_eq!(u32_at(bytes, bin_at + 4), CHUNK_BIN);
        assert_eq!(bin_len % 4, 0, "BIN chunk not 4-byte aligned");
        assert_eq!(bin_at + 8 + bin_len, bytes.len());
        (json, bytes[bin_at + 8..].to_vec())
    }

    #[test]
    fn glb_header_chunks_and_accessors_are_consistent() {
        let d = dem(9, 7, &[(3, 3), (0, 6)]);
        let (bytes, stats) = glb_mesh(&d, &ortho(&d), &MeshOptions::default()).unwrap();
        assert_eq!(stats.bytes, bytes.len());
        let (json, bin) = parse(&bytes);
        assert_eq!(json["asset"]["version"], "2.0");
        assert!(json["buffers"][0]["byteLength"].as_u64().unwrap() as usize <= bin.len());
        for v in json["bufferViews"].as_array().unwrap() {
            let (off, len) = (
                v["byteOffset"].as_u64().unwrap() as usize,
                v["byteLength"].as_u64().unwrap() as usize,
            );
            assert_eq!(off % 4, 0);
            assert!(off + len <= bin.len());
        }
        let acc = json["accessors"].as_array().unwrap();
        assert_eq!(acc[0]["count"].as_u64().unwrap() as usize, stats.vertices);
        assert_eq!(acc[1]["count"].as_u64().unwrap() as usize, stats.vertices);
        assert_eq!(acc[2]["count"].as_u64().unwrap() as usize, stats.vertices);
        assert_eq!(
            acc[3]["count"].as_u64().unwrap() as usize,
            3 * stats.triangles
        );
        // POSITION min/max are the true extremes of the data, and positions are (x, z, −y).
        let view = &json["bufferViews"][0];
        let off = view["byteOffset"].as_u64().unwrap() as usize;
        let pos: Vec<f32> = (0..stats.vertices * 3)
            .map(|k| f32::from_le_bytes(bin[off + 4 * k..off + 4 * k + 4].try_into().unwrap()))
            .collect();
        let (lo, hi) = min_max(&pos, 3);
        for k in 0..3 {
            assert_eq!(acc[0]["min"][k].as_f64().unwrap() as f32, lo[k]);
            assert_eq!(acc[0]["max"][k].as_f64().unwrap() as f32, hi[k]);
        }
        for p in pos.chunks_exact(3) {
            let (x, y, z) = (f64::from(p[0]), -f64::from(p[2]), p[1]);
            assert_eq!(
                d.height_nearest(x, y),
                z,
                "vertex ({x}, {y}) not on the DEM"
            );
        }
        // The embedded image is a PNG.
        let iv = &json["bufferViews"][json["images"][0]["bufferView"].as_u64().unwrap() as usize];
        let ioff = iv["byteOffset"].as_u64().unwrap() as usize;
        assert_eq!(&bin[ioff..ioff + 8], b"\x89PNG\r\n\x1a\n");
        assert_eq!(json["images"][0]["mimeType"], "image/png");
    }

    #[test]
    fn triangle_count_matches_analytic_count_for_nan_pattern() {
        // Full 6 × 5 grid: 5 × 4 blocks, two triangles each.
        let full = dem(6, 5, &[]);
        let (_, s) = glb_mesh(&full, &ortho(&full), &MeshOptions::default()).unwrap();
        assert_eq!((s.triangles, s.vertices), (40, 30));
        // One interior NaN node is in 6 of the triangles (SW–NE split): 1 + 2 + 2 + 1.
        let one = dem(6, 5, &[(2, 2)]);
        let (_, s) = glb_mesh(&one, &ortho(&one), &MeshOptions::default()).unwrap();
        assert_eq!((s.triangles, s.vertices), (34, 29));
        // A whole NaN column 3 cuts the blocks on both sides of it: 5 × 4 − 2 × 4 blocks left.
        let col: Vec<_> = (0..5).map(|r| (3, r)).collect();
        let cut = dem(6, 5, &col);
        let (_, s) = glb_mesh(&cut, &ortho(&cut), &MeshOptions::default()).unwrap();
        assert_eq!(s.triangles, 2 * (20 - 8));
        // A lone valid cell makes no triangle.
        let mut all: Vec<_> = (0..6).flat_map(|c| (0..5).map(move |r| (c, r))).collect();
        all.retain(|&p| p != (1, 1));
        let lone = dem(6, 5, &all);
        assert!(matches!(
            glb_mesh(&lone, &ortho(&lone), &MeshOptions::default()),
            Err(ProductError::EmptyMesh)
        ));
    }

    #[test]
    fn max_vertices_subsamples_the_grid() {
        let d = dem(40, 30, &[]);
        let (bytes, s) = glb_mesh(&d, &ortho(&d), &MeshOptions { max_vertices: 400 }).unwrap();
        assert_eq!(s.stride, 2);
        assert_eq!(s.vertices, 20 * 15);
        assert_eq!(s.triangles, 2 * 19 * 14);
        parse(&bytes);
    }
}
