use candle_core::{Device, Tensor};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::policy::learned::model::{AUX_DIM, NetInput};

fn small() -> NetShape {
    NetShape {
        image_px: 16,
        patch_px: 4,
        token_dim: 16,
        token_mlp_dim: 24,
        keypoints: 4,
        prompt_buckets: 32,
        lang_dim: 8,
        state_dim: 8,
        hidden_dim: 20,
        horizon: 3,
    }
}

fn batch(shape: &NetShape, b: usize, seed: u64) -> Batch {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let dev = Device::Cpu;
    let mut t = |rows: usize, cols: usize, lo: f32, hi: f32| {
        let v: Vec<f32> = (0..rows * cols).map(|_| rng.gen_range(lo..hi)).collect();
        Tensor::from_vec(v, (rows, cols), &dev).unwrap()
    };
    let rows = b * shape.tokens();
    Batch {
        input: NetInput {
            patches: [
                t(rows, shape.patch_len(), -0.5, 0.5),
                t(rows, shape.patch_len(), -0.5, 0.5),
            ],
            prompt: t(b, shape.prompt_buckets, 0.0, 0.3),
            state: t(b, STATE_FEATURES, -1.0, 1.0),
        },
        actions: t(b, shape.horizon * 7, -1.0, 1.0),
        aux: t(b, AUX_DIM, -1.0, 1.0),
    }
}

/// A network whose biases and positions are not zero, so their gradients are exercised.
fn net(shape: NetShape, seed: u64) -> Net {
    let net = Net::init(shape, seed).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed + 100);
    for (name, var) in &net.params {
        if name.ends_with(".b") || name.ends_with("pos") {
            let n = var.as_tensor().elem_count();
            let v: Vec<f32> = (0..n).map(|_| rng.gen_range(-0.2..0.2)).collect();
            let t = Tensor::from_vec(v, var.as_tensor().dims(), &Device::Cpu).unwrap();
            var.set(&t).unwrap();
        }
    }
    net
}

fn candle_loss(net: &Net, b: &Batch, aux_weight: f64) -> Tensor {
    let out = net.forward(&b.input).unwrap();
    let act = (out.actions - &b.actions)
        .unwrap()
        .abs()
        .unwrap()
        .mean_all()
        .unwrap();
    let aux = (out.aux - &b.aux)
        .unwrap()
        .abs()
        .unwrap()
        .mean_all()
        .unwrap();
    (act + (aux * aux_weight).unwrap()).unwrap()
}

fn max_abs(v: &[f32]) -> f32 {
    v.iter().fold(0.0f32, |m, x| m.max(x.abs()))
}

#[test]
fn loss_outputs_and_every_gradient_agree_with_candles_autograd() {
    let shape = small();
    let net = net(shape, 7);
    let opt = AdamW::new(&net.params, AdamWParams::default()).unwrap();
    let b = batch(&shape, 3, 1);
    let want_loss = candle_loss(&net, &b, 0.5);
    let grads = want_loss.backward().unwrap();
    let mut fused = FusedNet::new(&net, &opt).unwrap();
    let loss = fused.forward_backward(&b, 0.5).unwrap();
    let want = f64::from(want_loss.to_scalar::<f32>().unwrap());
    assert!(
        (loss - want).abs() < 1e-5,
        "loss {loss} against candle's {want}"
    );
    let out = net.forward(&b.input).unwrap();
    let hidden = values(&out.hidden).unwrap();
    let diff = hidden
        .iter()
        .zip(&fused.work.hidden)
        .fold(0.0f32, |m, (a, b)| m.max((a - b).abs()));
    assert!(diff < 1e-5, "hidden differs by {diff}");
    let mut checked = 0;
    for slot in fused.slots_mut() {
        let var = &net.params[&slot.name];
        let want = values(grads.get(var.as_tensor()).unwrap()).unwrap();
        let scale = max_abs(&want).max(1e-3);
        let worst = want
            .iter()
            .zip(&slot.g)
            .fold(0.0f32, |m, (a, b)| m.max((a - b).abs()));
        assert!(
            worst <= 2e-4 * scale,
            "{}: gradient differs by {worst} (largest {scale})",
            slot.name
        );
        checked += 1;
    }
    assert_eq!(checked, net.params.len());
}

#[test]
fn steps_track_candles_adamw_and_write_back_into_the_net() {
    let shape = small();
    let reference = net(shape, 3);
    let mut ref_opt = AdamW::new(&reference.params, AdamWParams::default()).unwrap();
    let net = net(shape, 3);
    let mut opt = AdamW::new(&net.params, AdamWParams::default()).unwrap();
    let mut fused = FusedNet::new(&net, &opt).unwrap();
    for i in 0..3 {
        let b = batch(&shape, 4, 10 + i);
        let g = candle_loss(&reference, &b, 0.5).backward().unwrap();
        ref_opt.step(&reference.params, &g, 1e-3).unwrap();
        fused.step(&b, 0.5, 1e-3).unwrap();
    }
    fused.write_back(&net, &mut opt).unwrap();
    assert_eq!(opt.step, 3);
    for (name, var) in &net.params {
        let got = values(var.as_tensor()).unwrap();
        let want = values(reference.params[name].as_tensor()).unwrap();
        // Three steps of 1e-3 each at most: the gradients' last digits move the updates
        // only where a moment is near zero.
        let worst = got
            .iter()
            .zip(&want)
            .fold(0.0f32, |m, (a, b)| m.max((a - b).abs()));
        assert!(worst < 1e-4, "{name}: weights differ by {worst}");
    }
    let moments = opt.tensors();
    let ref_moments = ref_opt.tensors();
    let m = values(&moments["m.fuse1.w"]).unwrap();
    let want = values(&ref_moments["m.fuse1.w"]).unwrap();
    let worst = m
        .iter()
        .zip(&want)
        .fold(0.0f32, |acc, (a, b)| acc.max((a - b).abs()));
    assert!(worst <= 1e-3 * max_abs(&want), "moments differ by {worst}");
    // A new FusedNet from the written-back state continues where this one stopped.
    let again = FusedNet::new(&net, &opt).unwrap();
    assert_eq!(again.step, 3);
    assert_eq!(again.top.fuse2_w.w, fused.top.fuse2_w.w);
    assert_eq!(again.top.fuse2_w.v, fused.top.fuse2_w.v);
}

/// Weights after `steps` fused steps on a pool of `threads` threads.
fn trained(threads: usize, steps: u64) -> Vec<Vec<f32>> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| {
        let shape = small();
        let net = Net::init(shape, 5).unwrap();
        let opt = AdamW::new(&net.params, AdamWParams::default()).unwrap();
        let mut fused = FusedNet::new(&net, &opt).unwrap();
        for i in 0..steps {
            fused.step(&batch(&shape, 5, i), 0.5, 1e-3).unwrap();
        }
        fused.slots_mut().iter().map(|s| s.w.clone()).collect()
    })
}

#[test]
fn training_is_bit_identical_per_seed_whatever_the_threads() {
    let one = trained(1, 4);
    assert_eq!(one, trained(1, 4));
    assert_eq!(one, trained(2, 4));
    assert_ne!(one, trained(1, 3));
}

#[test]
fn a_batch_that_does_not_fit_is_an_error_not_a_panic() {
    let shape = small();
    let net = Net::init(shape, 1).unwrap();
    let opt = AdamW::new(&net.params, AdamWParams::default()).unwrap();
    let mut fused = FusedNet::new(&net, &opt).unwrap();
    let mut b = batch(&shape, 2, 0);
    b.input.prompt = Tensor::zeros((2, 7), candle_core::DType::F32, &Device::Cpu).unwrap();
    let err = fused.step(&b, 0.5, 1e-3).unwrap_err().to_string();
    assert!(err.contains("do not fit the network"), "{err}");
}
