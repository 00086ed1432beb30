//! Where the translucent layers' bricks go within the GPU memory budget: whole on the device, or
//! through one brick pool the layers share.

/// Where the layers' bricks go within a budget: whole on the device, or through one pool the
/// layers share (drawn one after the other, each layer can use all its slots).
#[derive(Debug, Clone, PartialEq, Eq)]
pub(super) struct Placement {
    /// Per layer: its bricks whole on the device (else through the pool).
    pub(super) whole: Vec<bool>,
    /// Bytes of the shared pool (0 without one).
    pub(super) pool_bytes: u64,
}

/// The placement of layers needing `needs` bytes of bricks each (whole) within `budget`: all
/// whole when they fit; else the smallest whole while they take at most a quarter of the
/// budget, the rest through a pool of what is left (a tile of a layer needs the bricks of its
/// pixels through the whole depth, so the pool gets most).
pub(super) fn placement(needs: &[u64], budget: u64) -> Placement {
    if needs.iter().sum::<u64>() <= budget {
        return Placement {
            whole: vec![true; needs.len()],
            pool_bytes: 0,
        };
    }
    let mut order: Vec<usize> = (0..needs.len()).collect();
    order.sort_by_key(|&i| (needs[i], i));
    let mut whole = vec![false; needs.len()];
    let mut taken = 0;
    for i in order {
        if taken + needs[i] > budget / 4 {
            break;
        }
        taken += needs[i];
        whole[i] = true;
    }
    Placement {
        whole,
        pool_bytes: budget - taken,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layers_beyond_the_budget_share_one_pool_and_the_smallest_stay_whole() {
        // They fit: all whole.
        let all = placement(&[10, 20, 30], 60);
        assert_eq!((all.whole, all.pool_bytes), (vec![true; 3], 0));
        // 100 bytes for 10 + 20 + 30 + 40 + 50: the smallest whole within a quarter (10 + 20
        // > 25: only the 10), the rest through a pool of the other 90.
        let some = placement(&[30, 10, 50, 20, 40], 100);
        assert_eq!(some.whole, vec![false, true, false, false, false]);
        assert_eq!(some.pool_bytes, 90);
        // Equal needs: ties broken by position, deterministically.
        let ties = placement(&[8, 8, 8, 8], 24);
        assert_eq!(ties.whole, vec![false; 4]);
        assert_eq!(ties.pool_bytes, 24);
        assert_eq!(placement(&[8, 8, 8, 8], 32).whole, vec![true; 4]);
        // Nothing left: a pool of nothing (the upload then refuses with one line).
        assert_eq!(placement(&[1], 0).pool_bytes, 0);
    }
}
