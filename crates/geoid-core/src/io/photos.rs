//! A folder of photos as views: the images in it, each view named by its file stem.

use std::collections::HashSet;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::io::image::is_image_file;

/// One input photo.
#[derive(Debug, Clone)]
pub struct InputImage {
    /// The view's name: the file stem.
    pub name: String,
    /// The file.
    pub path: PathBuf,
}

/// The images in `dir` (PNG, JPEG, EXR), sorted by file name; two files with the same stem
/// are an error because views are named by stem.
pub fn list_images(dir: &Path) -> Result<Vec<InputImage>> {
    let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    let mut paths: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file() && is_image_file(p))
        .collect();
    paths.sort_by(|a, b| a.file_name().cmp(&b.file_name()));
    if paths.is_empty() {
        return Err(Error::Input(format!(
            "{}: no images (.png, .jpg, .jpeg, .exr) in this folder",
            dir.display()
        )));
    }
    let mut seen = HashSet::new();
    let mut out = Vec::with_capacity(paths.len());
    for path in paths {
        let name = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        if !seen.insert(name.clone()) {
            return Err(Error::Input(format!(
                "{}: two images share the name '{name}'; views are named by file stem, rename one",
                dir.display()
            )));
        }
        out.push(InputImage { name, path });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn images_are_listed_sorted_by_name_and_stems_must_be_unique() {
        let dir = tempfile::tempdir().unwrap();
        for n in ["b.png", "a.jpg", "c.exr", "notes.txt"] {
            std::fs::write(dir.path().join(n), b"x").unwrap();
        }
        let names: Vec<String> = list_images(dir.path())
            .unwrap()
            .into_iter()
            .map(|i| i.name)
            .collect();
        assert_eq!(names, ["a", "b", "c"]);
        std::fs::write(dir.path().join("a.png"), b"x").unwrap();
        let msg = list_images(dir.path()).unwrap_err().to_string();
        assert!(msg.contains("'a'"), "{msg}");
    }
}
