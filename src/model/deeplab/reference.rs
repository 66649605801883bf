//! A plain CPU forward of the networks in f32 ([`Cpu`] implements [`Ops`]): the oracle the GPU
//! kernels and the loader are tested against, itself tested against torchvision's logits.
//! Convolutions are im2col + a blocked matrix product, fast enough for the full-size
//! architectures in a test.

use super::layers::{Conv, Ops};
use std::convert::Infallible;

/// One frame's feature map, `[channels][height][width]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Map {
    pub channels: usize,
    pub height: usize,
    pub width: usize,
    pub data: Vec<f32>,
}

impl Map {
    pub fn new(channels: usize, height: usize, width: usize, data: Vec<f32>) -> Map {
        assert_eq!(data.len(), channels * height * width, "a [{channels}, {height}, {width}] map");
        Map { channels, height, width, data }
    }

    fn plane(&self, c: usize) -> &[f32] {
        let n = self.height * self.width;
        &self.data[c * n..(c + 1) * n]
    }
}

pub struct Cpu;

impl Ops for Cpu {
    type Map = Map;
    type Error = Infallible;

    fn dims(&self, x: &Map) -> [usize; 3] {
        [x.channels, x.height, x.width]
    }

    fn conv(&mut self, x: &Map, conv: &Conv, residual: Option<&Map>) -> Result<Map, Infallible> {
        Ok(conv2d(x, conv, residual))
    }

    fn max_pool(&mut self, x: &Map) -> Result<Map, Infallible> {
        Ok(max_pool_3x3s2(x))
    }

    fn global_average(&mut self, x: &Map) -> Result<Map, Infallible> {
        let data = (0..x.channels).map(|c| (x.plane(c).iter().map(|&v| f64::from(v)).sum::<f64>() / x.plane(c).len() as f64) as f32);
        Ok(Map::new(x.channels, 1, 1, data.collect()))
    }

    fn scale_channels(&mut self, x: &Map, scale: &Map) -> Result<Map, Infallible> {
        let n = x.height * x.width;
        let data = x.data.iter().enumerate().map(|(i, &v)| v * scale.data[i / n]).collect();
        Ok(Map::new(x.channels, x.height, x.width, data))
    }

    fn resize(&mut self, x: &Map, height: usize, width: usize) -> Result<Map, Infallible> {
        Ok(resize_bilinear(x, height, width))
    }

    fn concat(&mut self, parts: &[Map]) -> Result<Map, Infallible> {
        let (height, width) = (parts[0].height, parts[0].width);
        assert!(parts.iter().all(|p| (p.height, p.width) == (height, width)), "concatenated maps differ in size");
        let data = parts.iter().flat_map(|p| p.data.iter().copied()).collect();
        Ok(Map::new(parts.iter().map(|p| p.channels).sum(), height, width, data))
    }
}

/// `act(conv(x) + residual)` with zero padding.
pub fn conv2d(x: &Map, conv: &Conv, residual: Option<&Map>) -> Map {
    assert_eq!(x.channels, conv.cin, "conv input channels");
    let (ho, wo) = (conv.output(x.height), conv.output(x.width));
    let n = ho * wo;
    let groups = conv.spec.groups;
    let (cin_g, cout_g, kk) = (conv.cin / groups, conv.cout / groups, conv.k * conv.k);
    let mut y: Vec<f32> = conv.bias.iter().flat_map(|&b| std::iter::repeat_n(b, n)).collect();
    for g in 0..groups {
        let direct = conv.k == 1 && conv.spec.stride == 1;
        let col = if direct { Vec::new() } else { im2col(x, conv, g * cin_g..(g + 1) * cin_g, ho, wo) };
        let col: &[f32] = if direct { &x.data[g * cin_g * n..(g + 1) * cin_g * n] } else { &col };
        let rows = cin_g * kk;
        let weight = &conv.weight[g * cout_g * rows..(g + 1) * cout_g * rows];
        matmul_accumulate(weight, col, &mut y[g * cout_g * n..(g + 1) * cout_g * n], cout_g, rows, n);
    }
    if let Some(r) = residual {
        assert_eq!((r.channels, r.height, r.width), (conv.cout, ho, wo), "residual shape");
        y.iter_mut().zip(&r.data).for_each(|(v, &r)| *v += r);
    }
    let act = conv.spec.act;
    y.iter_mut().for_each(|v| *v = act.apply(*v));
    Map::new(conv.cout, ho, wo, y)
}

/// `[channels.len() * k * k][ho * wo]` taps of `x` for `conv`, 0 outside.
fn im2col(x: &Map, conv: &Conv, channels: std::ops::Range<usize>, ho: usize, wo: usize) -> Vec<f32> {
    let (k, s, d, p) = (conv.k, conv.spec.stride, conv.spec.dilation, conv.padding() as isize);
    let mut col = vec![0.0; channels.len() * k * k * ho * wo];
    for (ci, c) in channels.enumerate() {
        let plane = x.plane(c);
        for ky in 0..k {
            for kx in 0..k {
                let row = &mut col[((ci * k + ky) * k + kx) * ho * wo..][..ho * wo];
                for oy in 0..ho {
                    let iy = (oy * s + ky * d) as isize - p;
                    if iy < 0 || iy >= x.height as isize {
                        continue;
                    }
                    for ox in 0..wo {
                        let ix = (ox * s + kx * d) as isize - p;
                        if ix >= 0 && ix < x.width as isize {
                            row[oy * wo + ox] = plane[iy as usize * x.width + ix as usize];
                        }
                    }
                }
            }
        }
    }
    col
}

/// `y[m][n] += w[m][r] * col[r][n]`, in tiles of 8 rows x 256 columns kept in registers/L1.
fn matmul_accumulate(w: &[f32], col: &[f32], y: &mut [f32], m: usize, rows: usize, n: usize) {
    const TM: usize = 8;
    const TN: usize = 256;
    for n0 in (0..n).step_by(TN) {
        let tn = TN.min(n - n0);
        for m0 in (0..m).step_by(TM) {
            let tm = TM.min(m - m0);
            let mut acc = [[0.0f32; TN]; TM];
            for r in 0..rows {
                let c = &col[r * n + n0..r * n + n0 + tn];
                for (i, acc_row) in acc.iter_mut().enumerate().take(tm) {
                    let wv = w[(m0 + i) * rows + r];
                    for (a, &cv) in acc_row[..tn].iter_mut().zip(c) {
                        *a += wv * cv;
                    }
                }
            }
            for (i, acc_row) in acc.iter().enumerate().take(tm) {
                let out = &mut y[(m0 + i) * n + n0..(m0 + i) * n + n0 + tn];
                out.iter_mut().zip(&acc_row[..tn]).for_each(|(o, &a)| *o += a);
            }
        }
    }
}

/// `nn.MaxPool2d(kernel_size=3, stride=2, padding=1)`: the padding never wins.
pub fn max_pool_3x3s2(x: &Map) -> Map {
    let out = |size: usize| (size + 2 - 3) / 2 + 1;
    let (ho, wo) = (out(x.height), out(x.width));
    let mut data = Vec::with_capacity(x.channels * ho * wo);
    for c in 0..x.channels {
        let plane = x.plane(c);
        for oy in 0..ho {
            for ox in 0..wo {
                let mut best = f32::NEG_INFINITY;
                for iy in (2 * oy).saturating_sub(1)..(2 * oy + 2).min(x.height) {
                    for ix in (2 * ox).saturating_sub(1)..(2 * ox + 2).min(x.width) {
                        best = best.max(plane[iy * x.width + ix]);
                    }
                }
                data.push(best);
            }
        }
    }
    Map::new(x.channels, ho, wo, data)
}

/// Source indices and weights of `F.interpolate(mode="bilinear", align_corners=False)` along one
/// axis (`compute_source_index_and_lambda`): `(i0, i1, w0, w1)`.
pub fn bilinear_taps(input: usize, output: usize) -> Vec<(usize, usize, f32, f32)> {
    let scale = input as f32 / output as f32;
    (0..output)
        .map(|i| {
            if input == output {
                return (i, i, 1.0, 0.0);
            }
            let src = (scale * (i as f32 + 0.5) - 0.5).max(0.0);
            let i0 = (src.floor() as usize).min(input - 1);
            let w1 = (src - i0 as f32).clamp(0.0, 1.0);
            let i1 = if i0 < input - 1 { i0 + 1 } else { i0 };
            (i0, i1, 1.0 - w1, w1)
        })
        .collect()
}

pub fn resize_bilinear(x: &Map, height: usize, width: usize) -> Map {
    let (ty, tx) = (bilinear_taps(x.height, height), bilinear_taps(x.width, width));
    let mut data = Vec::with_capacity(x.channels * height * width);
    for c in 0..x.channels {
        let p = x.plane(c);
        let at = |y: usize, xx: usize| p[y * x.width + xx];
        for &(y0, y1, wy0, wy1) in &ty {
            for &(x0, x1, wx0, wx1) in &tx {
                let top = at(y0, x0) * wx0 + at(y0, x1) * wx1;
                let bottom = at(y1, x0) * wx0 + at(y1, x1) * wx1;
                data.push(top * wy0 + bottom * wy1);
            }
        }
    }
    Map::new(x.channels, height, width, data)
}

/// The class of highest logit at each pixel of `[classes, h, w]` logits (the first on ties, as
/// `torch.argmax`).
pub fn argmax(logits: &Map) -> Vec<u32> {
    let n = logits.height * logits.width;
    (0..n)
        .map(|i| {
            let mut best = 0;
            for c in 1..logits.channels {
                if logits.data[c * n + i] > logits.data[best * n + i] {
                    best = c;
                }
            }
            best as u32
        })
        .collect()
}
