//! Pixel rectangles: the windows a tracked frame is searched in.

/// A pixel rectangle: columns `x0..x1`, rows `y0..y1` (half-open).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Roi {
    /// First column.
    pub x0: usize,
    /// First row.
    pub y0: usize,
    /// One past the last column.
    pub x1: usize,
    /// One past the last row.
    pub y1: usize,
}

impl Roi {
    /// The rectangle of pixel centres within `[x0, x1] x [y0, y1]`
    /// (image coordinates, pixel centres at integers), clipped to a
    /// `width x height` image; empty when it misses the image or a bound
    /// is not finite.
    pub fn around(x0: f64, y0: f64, x1: f64, y1: f64, width: usize, height: usize) -> Roi {
        let clip = |v: f64, n: usize| {
            if v.is_nan() {
                0
            } else {
                v.clamp(0.0, n as f64) as usize
            }
        };
        let (a, b) = (clip(x0.ceil(), width), clip(x1.floor() + 1.0, width));
        let (c, d) = (clip(y0.ceil(), height), clip(y1.floor() + 1.0, height));
        if !(x0.is_finite() && x1.is_finite() && y0.is_finite() && y1.is_finite()) {
            return Roi::default();
        }
        Roi {
            x0: a,
            y0: c,
            x1: b.max(a),
            y1: d.max(c),
        }
    }

    /// Pixels inside.
    pub fn area(&self) -> usize {
        self.width() * self.height()
    }

    /// Columns.
    pub fn width(&self) -> usize {
        self.x1.saturating_sub(self.x0)
    }

    /// Rows.
    pub fn height(&self) -> usize {
        self.y1.saturating_sub(self.y0)
    }

    /// Whether it holds no pixel.
    pub fn is_empty(&self) -> bool {
        self.area() == 0
    }

    /// Whether the point `(x, y)` (image coordinates, pixel centres at
    /// integers) lies in one of its pixels.
    pub fn contains(&self, x: f64, y: f64) -> bool {
        x >= self.x0 as f64 - 0.5
            && x < self.x1 as f64 - 0.5
            && y >= self.y0 as f64 - 0.5
            && y < self.y1 as f64 - 0.5
    }

    /// Whether the two overlap or share an edge.
    fn meets(&self, other: &Roi) -> bool {
        self.x0 <= other.x1 && other.x0 <= self.x1 && self.y0 <= other.y1 && other.y0 <= self.y1
    }

    /// The smallest rectangle holding both.
    fn union(&self, other: &Roi) -> Roi {
        Roi {
            x0: self.x0.min(other.x0),
            y0: self.y0.min(other.y0),
            x1: self.x1.max(other.x1),
            y1: self.y1.max(other.y1),
        }
    }

    /// `rois` clipped to a `width x height` image, empty ones dropped, and
    /// any that overlap or touch replaced by their bounding box until none
    /// do: disjoint rectangles covering every pixel of `rois`, in a fixed
    /// order (sorted).
    pub fn merged(rois: &[Roi], width: usize, height: usize) -> Vec<Roi> {
        let mut out: Vec<Roi> = rois
            .iter()
            .map(|r| Roi {
                x0: r.x0.min(width),
                y0: r.y0.min(height),
                x1: r.x1.min(width),
                y1: r.y1.min(height),
            })
            .filter(|r| !r.is_empty())
            .collect();
        loop {
            let mut joined = false;
            'scan: for i in 0..out.len() {
                for j in i + 1..out.len() {
                    if out[i].meets(&out[j]) {
                        out[i] = out[i].union(&out[j]);
                        out.swap_remove(j);
                        joined = true;
                        break 'scan;
                    }
                }
            }
            if !joined {
                break;
            }
        }
        out.sort();
        out
    }
}

#[cfg(test)]
mod tests {
    use super::Roi;

    #[test]
    fn merged_rectangles_are_disjoint_and_cover_the_input() {
        let r = |x0, y0, x1, y1| Roi { x0, y0, x1, y1 };
        let input = [
            r(0, 0, 10, 10),
            r(5, 5, 20, 12),
            r(30, 30, 40, 40),
            r(40, 35, 50, 45),
            r(90, 90, 120, 130),
            r(60, 0, 60, 10),
        ];
        let out = Roi::merged(&input, 100, 100);
        assert_eq!(
            out,
            vec![r(0, 0, 20, 12), r(30, 30, 50, 45), r(90, 90, 100, 100)]
        );
        for (i, a) in out.iter().enumerate() {
            for b in &out[i + 1..] {
                assert!(!a.meets(b), "{a:?} {b:?}");
            }
        }
    }

    #[test]
    fn around_takes_the_pixel_centres_inside_and_clips() {
        let roi = Roi::around(2.5, -3.0, 7.0, 4.2, 6, 100);
        assert_eq!(
            roi,
            Roi {
                x0: 3,
                y0: 0,
                x1: 6,
                y1: 5
            }
        );
        assert!(roi.contains(3.0, 0.0) && roi.contains(5.4, 4.4));
        assert!(!roi.contains(5.6, 1.0));
        assert!(Roi::around(f64::NAN, 0.0, 5.0, 5.0, 10, 10).is_empty());
        assert!(Roi::around(20.0, 0.0, 30.0, 5.0, 10, 10).is_empty());
    }
}
