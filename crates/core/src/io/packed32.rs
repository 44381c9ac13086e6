//! `Vec<f32>` fields serialised as one byte string in binary formats: a tag byte, then 4
//! little-endian bytes per value. The tag makes the length 1 more than a multiple of 4, so a
//! reader tells the form apart from [`super::packed`]'s f64 bytes (a multiple of 8), which it
//! also takes (rounded to f32), as it takes a plain sequence of numbers: rows written while the
//! field was an f64 array still load. JSON keeps a plain sequence. Use as
//! `#[serde(with = "packed32")]`.
use serde::de::{self, SeqAccess, Visitor};
use serde::{Deserializer, Serializer};

/// First byte of the f32 form.
const TAG: u8 = b'4';

pub fn serialize<S: Serializer>(values: &[f32], s: S) -> Result<S::Ok, S::Error> {
    if s.is_human_readable() {
        return s.collect_seq(values);
    }
    let mut bytes = Vec::with_capacity(1 + 4 * values.len());
    bytes.push(TAG);
    bytes.extend(values.iter().flat_map(|v| v.to_le_bytes()));
    s.serialize_bytes(&bytes)
}

pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f32>, D::Error> {
    struct Values;
    impl<'de> Visitor<'de> for Values {
        type Value = Vec<f32>;

        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            f.write_str("a sequence of numbers or a byte string of little-endian f32s or f64s")
        }

        fn visit_bytes<E: de::Error>(self, bytes: &[u8]) -> Result<Vec<f32>, E> {
            match bytes.split_first() {
                Some((&TAG, rest)) if rest.len().is_multiple_of(4) => Ok(rest
                    .chunks_exact(4)
                    .map(|c| f32::from_le_bytes(c.try_into().expect("chunks of 4")))
                    .collect()),
                _ if bytes.len().is_multiple_of(8) => Ok(bytes
                    .chunks_exact(8)
                    .map(|c| f64::from_le_bytes(c.try_into().expect("chunks of 8")) as f32)
                    .collect()),
                _ => Err(E::invalid_length(
                    bytes.len(),
                    &"a tag byte and a multiple of 4 bytes, or a multiple of 8 bytes",
                )),
            }
        }

        fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Vec<f32>, A::Error> {
            let mut out = Vec::with_capacity(seq.size_hint().unwrap_or(0).min(1 << 20));
            while let Some(v) = seq.next_element::<f64>()? {
                out.push(v as f32);
            }
            Ok(out)
        }
    }
    d.deserialize_any(Values)
}

#[cfg(test)]
mod tests {
    use serde::{Deserialize, Serialize};

    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    struct Single {
        #[serde(with = "super")]
        v: Vec<f32>,
    }

    #[derive(Serialize)]
    struct Double {
        #[serde(with = "crate::io::packed")]
        v: Vec<f64>,
    }

    #[derive(Serialize)]
    struct Plain {
        v: Vec<f64>,
    }

    #[test]
    fn values_round_trip_in_half_the_bytes_and_f64_rows_load_rounded() {
        let v = vec![0.0f32, -0.0, 1e-40, f32::MAX, f32::NAN, 0.1, -3.5];
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        let packed = rmp_serde::to_vec_named(&Single { v: v.clone() }).unwrap();
        let back: Single = rmp_serde::from_slice(&packed).unwrap();
        assert_eq!(bits(&back.v), bits(&v));
        // Two f32s make 8 bytes, as one f64 would: the tag keeps them apart.
        let two = rmp_serde::to_vec_named(&Single { v: vec![1.0, 2.0] }).unwrap();
        let back: Single = rmp_serde::from_slice(&two).unwrap();
        assert_eq!(back.v, vec![1.0, 2.0]);
        let empty = rmp_serde::to_vec_named(&Single { v: vec![] }).unwrap();
        assert!(
            rmp_serde::from_slice::<Single>(&empty)
                .unwrap()
                .v
                .is_empty()
        );
        // Rows written as f64 bytes or as a plain sequence load, rounded to the nearest f32.
        let wide = vec![0.1f64, 1.0 / 3.0, -2.5e10];
        let want: Vec<f32> = wide.iter().map(|&x| x as f32).collect();
        for old in [
            rmp_serde::to_vec_named(&Double { v: wide.clone() }).unwrap(),
            rmp_serde::to_vec_named(&Plain { v: wide.clone() }).unwrap(),
        ] {
            assert_eq!(rmp_serde::from_slice::<Single>(&old).unwrap().v, want);
        }
        let long = vec![0.25f32; 1000];
        let single = rmp_serde::to_vec_named(&Single { v: long }).unwrap().len();
        let double = rmp_serde::to_vec_named(&Double {
            v: vec![0.25; 1000],
        })
        .unwrap()
        .len();
        assert!(single * 2 <= double + 16, "{single} bytes against {double}");
        let json = serde_json::to_string(&Single { v: vec![0.5, 2.0] }).unwrap();
        assert_eq!(json, r#"{"v":[0.5,2.0]}"#);
        assert_eq!(
            serde_json::from_str::<Single>(&json).unwrap().v,
            vec![0.5, 2.0]
        );
        // Neither form: a length of 3.
        assert!(rmp_serde::from_slice::<Single>(&[0x81, 0xa1, b'v', 0xc4, 3, 1, 2, 3]).is_err());
    }
}
