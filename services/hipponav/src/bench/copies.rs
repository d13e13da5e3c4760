//! Bytes a sender writes into a loaned iceoryx2 sample, measured: the builder
//! runs on a sample pre-filled with 0x00 and on one pre-filled with 0xFF; a
//! byte it wrote differs from at least one of the two fills, an untouched byte
//! from neither. `send(&msg)` copies the whole message (`size_of`).
use protocol::{Checkpoint, SpikeBatch, WeightChunk, WEIGHT_CHUNK};

/// Bytes of a `T` that `build` writes.
fn written<T>(build: impl Fn(&mut T)) -> usize {
    let n = std::mem::size_of::<T>();
    let run = |fill: u8| -> Vec<u8> {
        let mut m = Box::<T>::new_uninit();
        // SAFETY: every byte is initialised by write_bytes; protocol messages are
        // plain #[repr(C)] data valid for any bit pattern (as in a loaned sample,
        // see bus::Publisher::send_in_place).
        let t = unsafe {
            (*m).as_mut_ptr().write_bytes(fill, 1);
            &mut *(*m).as_mut_ptr()
        };
        build(t);
        // SAFETY: reads the n initialised bytes of the box.
        unsafe { std::slice::from_raw_parts((*m).as_ptr().cast::<u8>(), n).to_vec() }
    };
    let (zero, ones) = (run(0x00), run(0xFF));
    zero.iter()
        .zip(&ones)
        .filter(|(z, o)| **z != 0x00 || **o != 0xFF)
        .count()
}

/// (message, size_of, bytes written in place) for the messages built in place.
pub fn rows() -> Vec<(String, usize, usize)> {
    let mut v = Vec::new();
    for n in [1usize, 8, 64] {
        let ids: Vec<u32> = (0..n as u32).collect();
        v.push((
            format!("SpikeBatch, {n} spikes"),
            std::mem::size_of::<SpikeBatch>(),
            written(|b: &mut SpikeBatch| b.fill(7, 1, &ids).expect("fits")),
        ));
    }
    for n in [WEIGHT_CHUNK, 100] {
        let w = vec![0.5f32; n];
        v.push((
            format!("WeightChunk, {n} weights"),
            std::mem::size_of::<WeightChunk>(),
            written(|c: &mut WeightChunk| c.fill(9, 3, 4, 0, 1, &w).expect("fits")),
        ));
    }
    for n in [2_000usize, 20_000] {
        let json = "x".repeat(n);
        v.push((
            format!("Checkpoint, {n} B of JSON"),
            std::mem::size_of::<Checkpoint>(),
            written(|m: &mut Checkpoint| {
                m.seq = 1;
                m.iteration = 2;
                m.tick = 3;
                m.last_update = 4;
                m.json.set(&json).expect("fits");
            }),
        ));
    }
    v
}

#[cfg(test)]
mod tests {
    /// The claims of the fill functions' docs: only the used part is written.
    #[test]
    fn in_place_builders_write_only_what_they_use() {
        let r = super::rows();
        let get = |name: &str| r.iter().find(|(n, _, _)| n == name).unwrap().2;
        assert_eq!(get("SpikeBatch, 8 spikes"), 16 + 4 * 8);
        assert_eq!(get("WeightChunk, 100 weights"), 36 + 4 * 100);
        let cp = get("Checkpoint, 2000 B of JSON");
        assert!((2000..2100).contains(&cp), "{cp}");
    }
}
