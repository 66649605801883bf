use vidm::gpu::{AdapterRequest, Gpu, Recorder, Tensor};
use vidm::ops::conv::{conv2d, ConvGeometry, ConvWeights};
use vidm::rng::Normal;
#[test]
fn convbench() {
    let gpu = Gpu::new(&AdapterRequest::default()).unwrap();
    for (b, cin, cout, t, h, geo) in [(1usize, 256usize, 256usize, 1usize, 64usize, ConvGeometry::SAME3), (1, 64, 64, 4, 16, ConvGeometry::SAME3), (1, 512, 512, 1, 32, ConvGeometry::POINTWISE)] {
        let mut rng = Normal::new(1);
        let x = rng.fill(b*cin*t*h*h);
        let w = rng.fill(cout*cin*geo.k*geo.k);
        let bias = rng.fill(cout);
        let mut rec = Recorder::new(&gpu);
        let xt = Tensor::from_f32(&gpu, &x, &[b,cin,t,h,h], "x").unwrap();
        let wt = ConvWeights::upload(&rec, &w, &bias, cout, cin, geo.k, "w").unwrap();
        let _y = conv2d(&mut rec, &xt, &wt, geo, None, None, "c").unwrap();
        let (p, _) = rec.finish();
        p.run(&gpu).unwrap();
        let mut best = f64::MAX;
        for _ in 0..3 { let prof = p.profile(&gpu).unwrap().unwrap(); best = best.min(prof[0].1); }
        let flops = 2.0 * (b*cout*t*h*h*cin*geo.k*geo.k) as f64;
        println!("conv {cin}->{cout} k{} {h}x{h}x{t}: {best:.2} ms, {:.2} GFLOP/s", geo.k, flops / best / 1e6);
    }
}
