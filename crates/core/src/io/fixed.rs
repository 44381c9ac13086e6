//! Fixed-length arrays written exactly as [`super::packed`] and [`super::packed32`] write a
//! `Vec` of the same values, so a field can move from a `Vec` to an array (held inline, no
//! allocation of its own) without changing the rows a store keeps. A row whose array has the
//! wrong length is refused. Use as `#[serde(with = "fixed::f64s")]`, `fixed::f32s`, or
//! `fixed::optional_f64s` (an `Option` of an array, `None` written as an empty array, as the
//! `Vec` was when it was left empty).
use serde::de::Error;

fn sized<E: Error, T, const N: usize>(v: Vec<T>) -> Result<[T; N], E> {
    let len = v.len();
    v.try_into()
        .map_err(|_| E::invalid_length(len, &format!("{N} values").as_str()))
}

pub mod f64s {
    use serde::{Deserializer, Serializer};

    pub fn serialize<S: Serializer, const N: usize>(v: &[f64; N], s: S) -> Result<S::Ok, S::Error> {
        crate::io::packed::serialize(v, s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>, const N: usize>(
        d: D,
    ) -> Result<[f64; N], D::Error> {
        super::sized(crate::io::packed::deserialize(d)?)
    }
}

pub mod f32s {
    use serde::{Deserializer, Serializer};

    pub fn serialize<S: Serializer, const N: usize>(v: &[f32; N], s: S) -> Result<S::Ok, S::Error> {
        crate::io::packed32::serialize(v, s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>, const N: usize>(
        d: D,
    ) -> Result<[f32; N], D::Error> {
        super::sized(crate::io::packed32::deserialize(d)?)
    }
}

pub mod optional_f64s {
    use serde::{Deserializer, Serializer};

    pub fn serialize<S: Serializer, const N: usize>(
        v: &Option<[f64; N]>,
        s: S,
    ) -> Result<S::Ok, S::Error> {
        crate::io::packed::serialize(v.as_ref().map_or(&[][..], |v| &v[..]), s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>, const N: usize>(
        d: D,
    ) -> Result<Option<[f64; N]>, D::Error> {
        let v = crate::io::packed::deserialize(d)?;
        if v.is_empty() {
            return Ok(None);
        }
        super::sized(v).map(Some)
    }
}

#[cfg(test)]
mod tests {
    use serde::{Deserialize, Serialize};

    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    struct Fixed {
        #[serde(with = "super::f64s")]
        a: [f64; 3],
        #[serde(with = "super::f32s")]
        b: [f32; 2],
        #[serde(with = "super::optional_f64s")]
        c: Option<[f64; 2]>,
    }

    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    struct Vecs {
        #[serde(with = "crate::io::packed")]
        a: Vec<f64>,
        #[serde(with = "crate::io::packed32")]
        b: Vec<f32>,
        #[serde(with = "crate::io::packed")]
        c: Vec<f64>,
    }

    #[test]
    fn arrays_are_written_as_the_vecs_were_and_wrong_lengths_are_refused() {
        for (fixed, vecs) in [
            (
                Fixed {
                    a: [0.1, -2.0, f64::MAX],
                    b: [0.5, -1.25],
                    c: Some([3.0, 4.0]),
                },
                Vecs {
                    a: vec![0.1, -2.0, f64::MAX],
                    b: vec![0.5, -1.25],
                    c: vec![3.0, 4.0],
                },
            ),
            (
                Fixed {
                    a: [0.0; 3],
                    b: [0.0; 2],
                    c: None,
                },
                Vecs {
                    a: vec![0.0; 3],
                    b: vec![0.0; 2],
                    c: vec![],
                },
            ),
        ] {
            let bytes = rmp_serde::to_vec_named(&vecs).unwrap();
            assert_eq!(rmp_serde::to_vec_named(&fixed).unwrap(), bytes);
            assert_eq!(rmp_serde::from_slice::<Fixed>(&bytes).unwrap(), fixed);
            let json = serde_json::to_string(&vecs).unwrap();
            assert_eq!(serde_json::to_string(&fixed).unwrap(), json);
            assert_eq!(serde_json::from_str::<Fixed>(&json).unwrap(), fixed);
        }
        let short = Vecs {
            a: vec![1.0, 2.0],
            b: vec![0.0; 2],
            c: vec![],
        };
        let e = rmp_serde::from_slice::<Fixed>(&rmp_serde::to_vec_named(&short).unwrap())
            .unwrap_err()
            .to_string();
        assert!(e.contains("3 values"), "{e}");
    }
}
