//! The last few values of a gait quantity (a swing's length, a stride's height change),
//! and their median: what "recent strides" means to the engines and the output.

/// The last few values of a gait quantity, and their median. Fixed capacity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct History {
    values: [f64; Self::LEN],
    len: usize,
    next: usize,
}

impl History {
    /// How many values are kept.
    pub(crate) const LEN: usize = 5;

    pub(crate) fn new() -> Self {
        Self {
            values: [0.0; Self::LEN],
            len: 0,
            next: 0,
        }
    }

    pub(crate) fn push(&mut self, v: f64) {
        self.values[self.next] = v;
        self.next = (self.next + 1) % Self::LEN;
        self.len = (self.len + 1).min(Self::LEN);
    }

    /// How many values are held (at most [`Self::LEN`]).
    pub(crate) fn len(&self) -> usize {
        self.len
    }

    pub(crate) fn median(&self) -> Option<f64> {
        if self.len == 0 {
            return None;
        }
        let mut v = self.values;
        let v = &mut v[..self.len];
        v.sort_by(f64::total_cmp);
        Some(if self.len % 2 == 1 {
            v[self.len / 2]
        } else {
            0.5 * (v[self.len / 2 - 1] + v[self.len / 2])
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn history_medians() {
        let mut h = History::new();
        assert_eq!(h.median(), None);
        for v in [3.0, 1.0, 2.0] {
            h.push(v);
        }
        assert_eq!(h.median(), Some(2.0));
        for v in [10.0, 10.0, 10.0] {
            h.push(v);
        }
        // five are kept: [1, 2, 10, 10, 10]
        assert_eq!(h.median(), Some(10.0));
    }
}
