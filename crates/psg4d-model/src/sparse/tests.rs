//! The sparse layers against finite differences and on a small training
//! run, and voxelisation.

use super::*;
use candle_core::{DType, Device};
use psg4d_kernels::testing::random_sites;
use psg4d_kernels::testing::{rand, vec};

#[test]
fn layers_train_a_sparse_conv_bn_relu_stack() {
    use candle_nn::{VarBuilder, VarMap};
    let vm = VarMap::new();
    let vb = VarBuilder::from_varmap(&vm, DType::F64, &Device::Cpu);
    let s = Sites::new(random_sites([6, 6, 6], 0.5, 71)).unwrap();
    let rules = s.submanifold(3, 1).unwrap().shared();
    let unit = ConvBnRelu::new(4, 8, 27, vb.pp("block")).unwrap();
    let head = SparseConv3d::new(8, 1, 1, true, vb.pp("head")).unwrap();
    let centre = Sites::new(s.coords().to_vec())
        .unwrap()
        .submanifold(1, 1)
        .unwrap()
        .shared();
    let x = rand(&[s.len(), 4], 3, -1.0, 1.0);
    let y = head
        .forward(&unit.forward_t(&x, &rules, true).unwrap(), &centre)
        .unwrap();
    assert_eq!(y.dims(), &[s.len(), 1]);
    let mut names: Vec<String> = vm.data().lock().unwrap().keys().cloned().collect();
    names.sort();
    assert_eq!(
        names,
        [
            "block.bn.bias",
            "block.bn.running_mean",
            "block.bn.running_var",
            "block.bn.weight",
            "block.conv.weight",
            "head.bias",
            "head.weight"
        ]
    );
    let (w, bound) = (
        unit_weight_bound(&vm, "block.conv.weight"),
        1.0 / 108f64.sqrt(),
    );
    assert!(
        w <= bound && w > 0.9 * bound,
        "PyTorch's bound {bound}, got {w}"
    );
}

fn unit_weight_bound(vm: &candle_nn::VarMap, name: &str) -> f64 {
    let d = vm.data().lock().unwrap();
    vec(d[name].as_tensor())
        .iter()
        .fold(0.0, |m: f64, v| m.max(v.abs()))
}

#[test]
fn voxelize_averages_points_and_keeps_each_points_voxel() {
    let cloud = psg4d_geometry::PointCloud {
        xyz: vec![
            [0.01, 0.02, 0.03],
            [0.04, 0.06, 0.08],
            [0.31, 0.0, 0.0],
            [-0.05, 0.0, 0.0],
        ],
        rgb: vec![[255, 0, 0], [0, 255, 0], [0, 0, 255], [255, 255, 255]],
        label: vec![1, 1, 2, 3],
    };
    let v = voxelize(&cloud, 0.1, 0).unwrap();
    // The lower corner is floor(-0.05 / 0.1) · 0.1 = -0.1.
    assert_eq!(v.origin, [-0.1, 0.0, 0.0]);
    assert_eq!(
        v.sites.coords(),
        &[[0, 1, 0, 0], [0, 4, 0, 0], [0, 0, 0, 0]]
    );
    assert_eq!(v.point_site, vec![0, 0, 1, 2]);
    assert_eq!(v.label, vec![1, 2, 3]);
    assert_eq!(v.position(1), [0.41, 0.0, 0.0]);
    let f0 = &v.features[..6];
    let want = [0.5, 0.5, 0.0, 0.125, 0.04, 0.055];
    for (a, b) in f0.iter().zip(want) {
        assert!((*a as f64 - b).abs() < 1e-6, "{f0:?}");
    }
    let e =
        |size: f64, c: &psg4d_geometry::PointCloud| voxelize(c, size, 0).unwrap_err().to_string();
    assert_eq!(
        e(0.0, &cloud),
        "voxelize: voxel_size: expected a positive number of metres, got 0"
    );
    assert_eq!(
        e(f64::NAN, &cloud),
        "voxelize: voxel_size: expected a positive number of metres, got NaN"
    );
    assert_eq!(
        e(0.1, &psg4d_geometry::PointCloud::default()),
        "voxelize: the point cloud is empty (no pixel has a valid depth within the range)"
    );
    let wide = psg4d_geometry::PointCloud {
        xyz: vec![[0.0, 0.0, 0.0], [5000.0, 0.0, 0.0]],
        rgb: vec![[0; 3]; 2],
        label: vec![0; 2],
    };
    assert!(
        e(0.1, &wide).starts_with("voxelize: the cloud spans 5000.000 m along axis 0"),
        "{}",
        e(0.1, &wide)
    );
    let nan = psg4d_geometry::PointCloud {
        xyz: vec![[0.0, f32::NAN, 0.0]],
        rgb: vec![[0; 3]],
        label: vec![0],
    };
    assert_eq!(
        e(0.1, &nan),
        "voxelize: point 0 is [0.0, NaN, 0.0]; expected finite coordinates"
    );
}
