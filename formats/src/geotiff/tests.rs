use super::*;

fn sample_map() -> ElevationMap {
    let g = GridGeometry::new(-3.5, 1.25, 0.05, 7, 5).unwrap();
    let mut heights: Vec<f32> = (0..g.len()).map(|i| i as f32 * 0.01 - 0.1).collect();
    heights[3] = f32::NAN;
    let sigma: Vec<f32> = (0..g.len()).map(|i| 0.001 * i as f32).collect();
    ElevationMap::new(g, heights)
        .unwrap()
        .with_sigma(sigma)
        .unwrap()
}

fn same(a: &[f32], b: &[f32]) -> bool {
    a.len() == b.len()
        && a.iter()
            .zip(b)
            .all(|(x, y)| x.to_bits() == y.to_bits() || (x.is_nan() && y.is_nan()))
}

#[test]
fn round_trip_keeps_geometry_heights_nodata_and_sigma() {
    let dir = tempfile::tempdir().unwrap();
    let tif = dir.path().join("dem.tif");
    let dem = sample_map();
    let files = write_dem(&tif, &dem).unwrap();
    assert_eq!(files.sigma, Some(dir.path().join("dem_sigma.tif")));
    let back = read_dem(&tif).unwrap();
    assert_eq!(back.grid(), dem.grid());
    assert!(same(back.heights(), dem.heights()));
    assert!(same(back.sigma().unwrap(), dem.sigma().unwrap()));
    // The TIFF alone (no JSON) gives the same geometry and heights.
    std::fs::remove_file(&files.metadata).unwrap();
    let bare = read_dem(&tif).unwrap();
    assert_eq!(bare.grid(), dem.grid());
    assert!(same(bare.heights(), dem.heights()));
    assert!(bare.sigma().is_none());
}

#[test]
fn writes_the_gdal_tags() {
    let dir = tempfile::tempdir().unwrap();
    let tif = dir.path().join("dem.tif");
    write_dem(&tif, &sample_map()).unwrap();
    let mut d = Decoder::new(File::open(&tif).unwrap()).unwrap();
    assert_eq!(d.get_tag_ascii_string(Tag::GdalNodata).unwrap(), "nan");
    assert_eq!(
        d.get_tag_f64_vec(Tag::ModelTiepointTag).unwrap(),
        vec![0.0, 0.0, 0.0, -3.5, 1.5, 0.0]
    );
    assert_eq!(
        d.get_tag_f64_vec(Tag::ModelPixelScaleTag).unwrap(),
        vec![0.05, 0.05, 0.0]
    );
    let keys = d.get_tag_u16_vec(Tag::GeoKeyDirectoryTag).unwrap();
    assert_eq!(geokey_value(&keys, geokey::MODEL_TYPE), Some(32767));
}

#[test]
fn rejects_unknown_metadata_version_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let tif = dir.path().join("dem.tif");
    let files = write_dem(&tif, &sample_map()).unwrap();
    let text = std::fs::read_to_string(&files.metadata).unwrap();
    std::fs::write(
        &files.metadata,
        text.replace("robust-dem/1", "robust-dem/2"),
    )
    .unwrap();
    let err = read_dem(&tif).unwrap_err();
    assert!(
        matches!(err, DemFileError::UnknownFormat { ref found, .. } if found == "robust-dem/2")
    );
    assert!(err.to_string().contains("robust-dem/2"), "{err}");
}

#[test]
fn rejects_metadata_that_disagrees_with_the_tiff() {
    let dir = tempfile::tempdir().unwrap();
    let tif = dir.path().join("dem.tif");
    let files = write_dem(&tif, &sample_map()).unwrap();
    let mut meta = read_metadata(&files.metadata).unwrap();
    meta.cell_m = 0.1;
    std::fs::write(&files.metadata, serde_json::to_string(&meta).unwrap()).unwrap();
    assert!(matches!(read_dem(&tif), Err(DemFileError::Mismatch { .. })));
}

#[test]
fn rejects_a_plain_tiff_without_georeferencing() {
    let dir = tempfile::tempdir().unwrap();
    let tif = dir.path().join("plain.tif");
    let mut enc = TiffEncoder::new(File::create(&tif).unwrap()).unwrap();
    enc.write_image::<Gray32Float>(2, 2, &[0.0; 4]).unwrap();
    let err = read_dem(&tif).unwrap_err();
    assert!(err.to_string().contains("ModelPixelScaleTag"), "{err}");
}
