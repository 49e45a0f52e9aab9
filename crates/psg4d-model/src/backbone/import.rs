//! Torchvision ResNet weights (`.safetensors` or PyTorch `.pth`) into both
//! branches by name: `conv1.weight` → `backbone_rgb.conv1.weight` and
//! `backbone_depth.conv1.weight`, and so on; the depth branch's first
//! convolution takes the RGB kernel averaged over its three input channels
//! for the depth channel and zeros for the validity channel. The
//! classifier (`fc.*`) and `num_batches_tracked` are skipped.

use crate::error::{ModelError, Result};
use candle_core::{Device, Tensor};
use candle_nn::VarMap;
use std::collections::BTreeMap;
use std::path::Path;

/// What an import did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ImportReport {
    /// Variables set.
    pub loaded: usize,
    /// File entries not used (classifier, counters).
    pub skipped: Vec<String>,
}

fn read(path: &Path) -> Result<BTreeMap<String, Tensor>> {
    let what = path.display().to_string();
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
    if ext == "safetensors" {
        crate::engine::check_safetensors(path)?;
        Ok(candle_core::safetensors::load(path, &Device::Cpu)
            .map_err(ModelError::tensor(what))?
            .into_iter()
            .collect())
    } else {
        Ok(candle_core::pickle::read_all(path)
            .map_err(|e| ModelError::invalid(path, format!("not a PyTorch state dict ({e})")))?
            .into_iter()
            .collect())
    }
}

/// Loads `path` into the model's variables in `vm`.
pub fn load_torchvision(vm: &VarMap, path: &Path) -> Result<ImportReport> {
    let file = read(path)?;
    let what = path.display().to_string();
    let vars = vm.data().lock().expect("var map lock");
    let mut report = ImportReport {
        loaded: 0,
        skipped: Vec::new(),
    };
    for (key, t) in &file {
        if key.starts_with("fc.") || key.ends_with("num_batches_tracked") {
            report.skipped.push(key.clone());
            continue;
        }
        let t = t
            .to_dtype(candle_core::DType::F32)
            .map_err(ModelError::tensor(format!("{what}: {key}")))?;
        for branch in ["backbone_rgb", "backbone_depth"] {
            let name = format!("{branch}.{key}");
            let Some(var) = vars.get(&name) else {
                if branch == "backbone_depth"
                    && !vars.keys().any(|k| k.starts_with("backbone_depth."))
                {
                    continue; // the RGB-only variant
                }
                return Err(ModelError::invalid(
                    path,
                    format!("{key}: no such variable in the model ({name})"),
                ));
            };
            let value = if branch == "backbone_depth" && key == "conv1.weight" {
                let at = format!("{what}: {key}");
                let (o, _, kh, kw) = t.dims4().map_err(ModelError::tensor(at.clone()))?;
                let zeros = Tensor::zeros((o, 1, kh, kw), candle_core::DType::F32, t.device());
                t.mean_keepdim(1)
                    .and_then(|mean| Tensor::cat(&[mean, zeros?], 1))
                    .map_err(ModelError::tensor(at))?
            } else {
                t.clone()
            };
            if value.dims() != var.as_tensor().dims() {
                return Err(ModelError::invalid(
                    path,
                    format!(
                        "{key}: shape {:?} does not fit {name} {:?} (torchvision weights need \"width\": 1.0 and the same depth)",
                        value.dims(),
                        var.as_tensor().dims()
                    ),
                ));
            }
            value
                .to_device(var.device())
                .and_then(|v| var.set(&v))
                .map_err(ModelError::tensor(format!("{what}: {key}")))?;
            report.loaded += 1;
        }
    }
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stage1::config::SegConfig;
    use crate::stage1::model::SegModel;
    use candle_core::DType;
    use candle_nn::VarBuilder;
    use std::collections::HashMap;

    #[test]
    fn torchvision_names_fill_both_branches() {
        let dev = Device::Cpu;
        let mut cfg = SegConfig::cpu_small(4);
        cfg.width = 1.0;
        let vm = VarMap::new();
        let _m = SegModel::new(&cfg, VarBuilder::from_varmap(&vm, DType::F32, &dev)).unwrap();
        // A state dict in torchvision's names, built from the RGB branch's shapes.
        let mut sd: HashMap<String, Tensor> = HashMap::new();
        for (k, v) in vm.data().lock().unwrap().iter() {
            if let Some(tv) = k.strip_prefix("backbone_rgb.") {
                let n = v.as_tensor().elem_count();
                let vals: Vec<f32> = (0..n).map(|i| (i % 97) as f32 * 0.01).collect();
                sd.insert(
                    tv.to_string(),
                    Tensor::from_vec(vals, v.as_tensor().dims(), &dev).unwrap(),
                );
            }
        }
        sd.insert(
            "fc.weight".into(),
            Tensor::zeros((1000, 512), DType::F32, &dev).unwrap(),
        );
        sd.insert(
            "bn1.num_batches_tracked".into(),
            Tensor::zeros((), DType::I64, &dev).unwrap(),
        );
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("resnet18.safetensors");
        candle_core::safetensors::save(&sd, &p).unwrap();
        let rep = load_torchvision(&vm, &p).unwrap();
        assert_eq!(
            rep.skipped,
            vec![
                "bn1.num_batches_tracked".to_string(),
                "fc.weight".to_string()
            ]
        );
        assert_eq!(rep.loaded, 2 * (sd.len() - 2));
        let data = vm.data().lock().unwrap();
        let w = |n: &str| {
            data[n]
                .as_tensor()
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap()
        };
        assert_eq!(
            w("backbone_rgb.layer2.0.downsample.0.weight"),
            sd["layer2.0.downsample.0.weight"]
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap()
        );
        assert_eq!(
            w("backbone_depth.layer4.1.bn2.running_var"),
            w("backbone_rgb.layer4.1.bn2.running_var")
        );
        // Depth conv1: channel 0 is the RGB mean, channel 1 (validity) zero.
        let t = data["backbone_depth.conv1.weight"].as_tensor();
        let k: Vec<Vec<Vec<Vec<f32>>>> = (0..t.dim(0).unwrap())
            .map(|o| t.get(o).unwrap().to_vec3::<f32>().unwrap())
            .collect();
        let src = &sd["conv1.weight"];
        for o in [0usize, 7, 63] {
            let s = src.get(o).unwrap().to_vec3::<f32>().unwrap();
            for y in [0usize, 3, 6] {
                for x in [0usize, 2, 6] {
                    let mean = (s[0][y][x] + s[1][y][x] + s[2][y][x]) / 3.0;
                    assert!((k[o][0][y][x] - mean).abs() < 1e-6);
                    assert_eq!(k[o][1][y][x], 0.0);
                }
            }
        }
        drop(data);
        // The wrong width is refused with the key and the shapes.
        let small = VarMap::new();
        let _s = SegModel::new(
            &SegConfig::cpu_small(4),
            VarBuilder::from_varmap(&small, DType::F32, &dev),
        )
        .unwrap();
        let err = load_torchvision(&small, &p).unwrap_err().to_string();
        assert!(
            err.contains("does not fit") && err.contains("\"width\": 1.0"),
            "{err}"
        );
    }
}
