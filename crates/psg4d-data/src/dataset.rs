//! Opening a dataset of any supported layout.

use crate::error::{DataError, Result};
use crate::lenient::ReadOptions;
use crate::video::{Dataset, Layout};
use crate::{gta, hoi, native};
use std::path::Path;

/// Which layout the folder holds, by its annotation file.
pub fn detect_layout(root: &Path) -> Option<Layout> {
    if root.join("dataset.json").is_file() {
        Some(Layout::Native)
    } else if root.join(gta::ANNOTATION_FILE).is_file() {
        Some(Layout::Gta)
    } else if hoi::annotation_path(root).is_some() {
        Some(Layout::Hoi)
    } else {
        None
    }
}

/// Opens a dataset folder in the given layout, or the detected one.
pub fn open_dataset(root: &Path, layout: Option<Layout>) -> Result<Box<dyn Dataset>> {
    open_dataset_with(root, layout, ReadOptions::default())
}

/// Opens a dataset folder with read options (`--lenient`).
pub fn open_dataset_with(
    root: &Path,
    layout: Option<Layout>,
    options: ReadOptions,
) -> Result<Box<dyn Dataset>> {
    let layout = match layout.or_else(|| detect_layout(root)) {
        Some(l) => l,
        None => {
            return Err(DataError::invalid(
                root,
                format!(
                "not a dataset: expected dataset.json (native), {} (PSG4D-GTA) or {} (PSG4D-HOI)",
                gta::ANNOTATION_FILE,
                hoi::ANNOTATION_FILE
            ),
            ))
        }
    };
    Ok(match layout {
        Layout::Native => Box::new(native::NativeDataset::open(root)?),
        Layout::Gta => Box::new(gta::GtaDataset::open_with(root, options)?),
        Layout::Hoi => Box::new(hoi::HoiDataset::open_with(root, options)?),
    })
}
