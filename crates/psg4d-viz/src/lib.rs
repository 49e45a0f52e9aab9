//! Visual output for PSG-4D: mask overlays, relation timelines, animated
//! previews and 3D export.
//!
//! Not built yet: a placeholder in the workspace map for the pipeline issue.
