//! A particle's landmark map, persistent so particles share structure: a red-black tree (rpds,
//! `Arc` nodes) keyed by (grid cell x, grid cell y, landmark id). Copying a map for a resampled
//! particle is O(1); an update copies one root-to-leaf path, O(log N); a gated candidate query
//! walks the few grid rows around a point, each a key-range scan. So a filter step costs
//! O(M log N) for M particles and N landmarks instead of O(M N) copying.

use rpds::RedBlackTreeMapSync;

/// Tree key: the landmark's grid cell, then its id (unique within the map).
pub type Key = (i32, i32, u32);

/// One landmark estimate, stored in f32 exactly as the kernels read and write it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Landmark {
    pub id: u32,
    pub x: f32,
    pub y: f32,
    /// Covariance xx, xy, yy.
    pub cov: [f32; 3],
    /// Existence count (see `filter::Existence`).
    pub count: i32,
}

#[derive(Clone)]
pub struct LandmarkMap {
    tree: RedBlackTreeMapSync<Key, Landmark>,
    cell: f32,
    next_id: u32,
}

impl LandmarkMap {
    /// An empty map whose grid cells are `cell` metres wide (about the candidate gate radius).
    pub fn new(cell: f32) -> LandmarkMap {
        LandmarkMap { tree: RedBlackTreeMapSync::new_sync(), cell: cell.max(1e-3), next_id: 0 }
    }

    pub fn len(&self) -> usize {
        self.tree.size()
    }

    pub fn is_empty(&self) -> bool {
        self.tree.size() == 0
    }

    fn cell_of(&self, x: f32, y: f32) -> (i32, i32) {
        ((x / self.cell).floor() as i32, (y / self.cell).floor() as i32)
    }

    pub fn key_of(&self, lm: &Landmark) -> Key {
        let (cx, cy) = self.cell_of(lm.x, lm.y);
        (cx, cy, lm.id)
    }

    /// Adds a landmark under a fresh id and returns the id.
    pub fn insert_new(&mut self, x: f32, y: f32, cov: [f32; 3], count: i32) -> u32 {
        let id = self.next_id;
        self.next_id += 1;
        let lm = Landmark { id, x, y, cov, count };
        self.tree.insert_mut(self.key_of(&lm), lm);
        id
    }

    /// Replaces the landmark stored under `old` (moving it to its new cell if it changed cell).
    pub fn update(&mut self, old: Key, lm: Landmark) {
        let new = self.key_of(&lm);
        if new != old {
            self.tree.remove_mut(&old);
        }
        self.tree.insert_mut(new, lm);
    }

    pub fn get(&self, key: &Key) -> Option<&Landmark> {
        self.tree.get(key)
    }

    pub fn remove(&mut self, key: &Key) {
        self.tree.remove_mut(key);
    }

    /// Landmarks whose grid cell touches the disc of `radius` around (x, y), then filtered to
    /// the disc itself, with their keys.
    pub fn near(&self, x: f32, y: f32, radius: f32) -> impl Iterator<Item = (Key, &Landmark)> + '_ {
        let (cx0, cy0) = self.cell_of(x - radius, y - radius);
        let (cx1, cy1) = self.cell_of(x + radius, y + radius);
        let r2 = radius * radius;
        (cx0..=cx1).flat_map(move |cx| {
            self.tree
                .range((cx, cy0, 0)..=(cx, cy1, u32::MAX))
                .filter(move |(_, l)| (l.x - x).powi(2) + (l.y - y).powi(2) <= r2)
                .map(|(k, l)| (*k, l))
        })
    }

    pub fn iter(&self) -> impl Iterator<Item = &Landmark> + '_ {
        self.tree.values()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn near_finds_exactly_the_landmarks_in_the_disc() {
        let mut m = LandmarkMap::new(5.0);
        let pts: Vec<(f32, f32)> =
            (0..400).map(|i| ((i % 20) as f32 * 3.1 - 30.0, (i / 20) as f32 * 2.7 - 25.0)).collect();
        for &(x, y) in &pts {
            m.insert_new(x, y, [1.0, 0.0, 1.0], 1);
        }
        for &(qx, qy, r) in &[(0.0f32, 0.0f32, 6.0f32), (-29.0, 20.0, 4.0), (12.3, -7.7, 11.0)] {
            let mut got: Vec<u32> = m.near(qx, qy, r).map(|(_, l)| l.id).collect();
            got.sort();
            let want: Vec<u32> = pts
                .iter()
                .enumerate()
                .filter(|(_, (x, y))| (x - qx).powi(2) + (y - qy).powi(2) <= r * r)
                .map(|(i, _)| i as u32)
                .collect();
            assert_eq!(got, want, "query ({qx}, {qy}, {r})");
        }
    }

    #[test]
    fn copies_share_structure_and_diverge_independently() {
        let mut a = LandmarkMap::new(5.0);
        let id = a.insert_new(1.0, 1.0, [1.0, 0.0, 1.0], 1);
        let b = a.clone();
        let key = a.key_of(a.iter().next().unwrap());
        a.update(key, Landmark { id, x: 40.0, y: -3.0, cov: [0.5, 0.0, 0.5], count: 2 });
        assert_eq!(b.iter().next().unwrap().x, 1.0, "the copy keeps its own version");
        assert_eq!(a.near(40.0, -3.0, 0.1).count(), 1, "the moved landmark is in its new cell");
        assert_eq!(a.near(1.0, 1.0, 0.1).count(), 0);
        let moved = *a.iter().next().unwrap();
        a.remove(&a.key_of(&moved));
        assert!(a.is_empty() && b.len() == 1);
    }
}
