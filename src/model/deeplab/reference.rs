//! A plain CPU forward of the networks in f32 ([`Cpu`] implements [`Ops`]): the oracle the GPU
//! kernels and the loader are tested against, itself tested against torchvision's logits.
//! Convolutions are im2col + a blocked matrix product in f32, fast enough for the full-size
//! architectures in a test (the ops' f64 `conv2d_grouped_ref` is for small shapes); the other
//! operations are the ops' CPU references.

use super::layers::{Conv, Ops};
use crate::ops::quantize::argmax_channels_ref;
use crate::ops::resample::{global_avg_pool_ref, max_pool3x3s2_ref, resize_bilinear_ref};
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

    fn conv(&mut self, x: &Map, conv: &Conv, scale: Option<&Map>, residual: Option<&Map>) -> Result<Map, Infallible> {
        Ok(match scale {
            Some(s) => {
                let n = x.height * x.width;
                let data = x.data.iter().enumerate().map(|(i, &v)| v * s.data[i / n]).collect();
                conv2d(&Map::new(x.channels, x.height, x.width, data), conv, residual)
            }
            None => conv2d(x, conv, residual),
        })
    }

    fn max_pool(&mut self, x: &Map) -> Result<Map, Infallible> {
        let data = max_pool3x3s2_ref(&x.data, x.channels, x.height, x.width);
        let out = |size: usize| (size + 2 - 3) / 2 + 1;
        Ok(Map::new(x.channels, out(x.height), out(x.width), data))
    }

    fn global_average(&mut self, x: &Map) -> Result<Map, Infallible> {
        Ok(Map::new(x.channels, 1, 1, global_avg_pool_ref(&x.data, x.channels)))
    }

    fn resize(&mut self, x: &Map, height: usize, width: usize) -> Result<Map, Infallible> {
        Ok(Map::new(x.channels, height, width, resize_bilinear_ref(&x.data, x.channels, x.height, x.width, height, width)))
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

/// The class of highest logit at each pixel of `[classes, h, w]` logits (the first on ties, as
/// `torch.argmax`).
pub fn argmax(logits: &Map) -> Vec<u32> {
    argmax_channels_ref(&logits.data, 1, logits.channels)
}
