//! Helpers shared by the reader tests.
#![allow(dead_code)]

use brickcast_testing::data_path;
use std::path::PathBuf;

/// A temporary folder removed on drop.
pub struct TempDir(pub PathBuf);
impl TempDir {
    pub fn new(tag: &str) -> Self {
        let p = std::env::temp_dir().join(format!("brickcast-test-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).unwrap();
        Self(p)
    }
}
impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// The LIDC slice files with their ImagePositionPatient z, sorted by it (read here independently of the
/// loader).
pub fn lidc_sorted() -> Option<Vec<(f64, PathBuf)>> {
    let d = data_path("lidc-chest-ct-dicom/dicom")?;
    let mut v: Vec<(f64, PathBuf)> = std::fs::read_dir(d)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "dcm"))
        .map(|p| {
            let o = dicom_object::OpenFileOptions::new()
                .read_until(dicom_dictionary_std::tags::PIXEL_DATA)
                .open_file(&p)
                .unwrap();
            let z = o
                .element(dicom_dictionary_std::tags::IMAGE_POSITION_PATIENT)
                .unwrap()
                .to_multi_float64()
                .unwrap()[2];
            (z, p)
        })
        .collect();
    v.sort_by(|a, b| a.0.total_cmp(&b.0));
    Some(v)
}
