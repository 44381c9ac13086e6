//! `Vec<f64>` fields serialised as one byte string (8 little-endian bytes per value) in binary
//! formats: MessagePack spends 9 bytes on each f64 of a sequence, so the model rows (prototypes,
//! error histories, local maps: almost all f64) shrink by a ninth, bit for bit the same values,
//! NaN included. Human-readable formats (JSON) keep a plain sequence of numbers, and the reader
//! takes either form, so rows written before still load. Use as `#[serde(with = "packed")]`.
use serde::de::{self, SeqAccess, Visitor};
use serde::{Deserializer, Serializer};

pub fn serialize<S: Serializer>(values: &[f64], s: S) -> Result<S::Ok, S::Error> {
    if s.is_human_readable() {
        return s.collect_seq(values);
    }
    let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    s.serialize_bytes(&bytes)
}

pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
    struct Values;
    impl<'de> Visitor<'de> for Values {
        type Value = Vec<f64>;

        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            f.write_str("a sequence of numbers or a byte string of little-endian f64s")
        }

        fn visit_bytes<E: de::Error>(self, bytes: &[u8]) -> Result<Vec<f64>, E> {
            if !bytes.len().is_multiple_of(8) {
                return Err(E::invalid_length(bytes.len(), &"a multiple of 8 bytes"));
            }
            Ok(bytes
                .chunks_exact(8)
                .map(|c| f64::from_le_bytes(c.try_into().expect("chunks of 8")))
                .collect())
        }

        fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Vec<f64>, A::Error> {
            let mut out = Vec::with_capacity(seq.size_hint().unwrap_or(0).min(1 << 20));
            while let Some(v) = seq.next_element()? {
                out.push(v);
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
    struct Packed {
        #[serde(with = "super")]
        v: Vec<f64>,
    }

    #[derive(Serialize)]
    struct Plain {
        v: Vec<f64>,
    }

    #[test]
    fn values_round_trip_bit_for_bit_in_a_ninth_less_and_old_rows_still_load() {
        let v = vec![
            0.0,
            -0.0,
            1.5e-300,
            f64::MAX,
            f64::NAN,
            f64::NEG_INFINITY,
            0.1,
        ];
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        let packed = rmp_serde::to_vec_named(&Packed { v: v.clone() }).unwrap();
        let back: Packed = rmp_serde::from_slice(&packed).unwrap();
        assert_eq!(bits(&back.v), bits(&v));
        // A row written before, as a MessagePack sequence, reads the same.
        let plain = rmp_serde::to_vec_named(&Plain { v: v.clone() }).unwrap();
        let old: Packed = rmp_serde::from_slice(&plain).unwrap();
        assert_eq!(bits(&old.v), bits(&v));
        let long = vec![0.25; 1000];
        let (p, q) = (
            rmp_serde::to_vec_named(&Packed { v: long.clone() })
                .unwrap()
                .len(),
            rmp_serde::to_vec_named(&Plain { v: long }).unwrap().len(),
        );
        assert!(p < q && (q - p) * 9 >= q - 40, "{p} bytes against {q}");
        // JSON stays a list of numbers.
        let json = serde_json::to_string(&Packed { v: vec![0.5, 2.0] }).unwrap();
        assert_eq!(json, r#"{"v":[0.5,2.0]}"#);
        assert_eq!(
            serde_json::from_str::<Packed>(&json).unwrap(),
            Packed { v: vec![0.5, 2.0] }
        );
        assert!(rmp_serde::from_slice::<Packed>(&[0x81, 0xa1, b'v', 0xc4, 3, 1, 2, 3]).is_err());
    }
}
