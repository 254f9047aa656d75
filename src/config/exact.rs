//! Fixed-size arrays of the configuration read with exactly their number of elements:
//! serde's own array impl takes the first N elements of a longer TOML array and the rest
//! (of any type) is silently dropped, so `r_airflow = [0.3, 0.3, 0.3, -5.0, nan]` would
//! load. Use with `#[serde(deserialize_with = "…")]`.

use serde::de::Error;
use serde::{Deserialize, Deserializer};

fn exactly<E: Error, T, const N: usize>(v: Vec<T>) -> Result<[T; N], E> {
    let n = v.len();
    v.try_into()
        .map_err(|_| E::invalid_length(n, &format!("an array of exactly {N} elements").as_str()))
}

/// `[T; N]`, exactly N elements.
pub fn array<'de, D, T, const N: usize>(d: D) -> Result<[T; N], D::Error>
where
    D: Deserializer<'de>,
    T: Deserialize<'de>,
{
    exactly(Vec::<T>::deserialize(d)?)
}

/// `Option<[T; N]>`, exactly N elements when given (the field needs `#[serde(default)]`).
pub fn option_array<'de, D, T, const N: usize>(d: D) -> Result<Option<[T; N]>, D::Error>
where
    D: Deserializer<'de>,
    T: Deserialize<'de>,
{
    Option::<Vec<T>>::deserialize(d)?.map(exactly).transpose()
}

/// `[[T; C]; R]`, exactly R rows of exactly C elements.
pub fn matrix<'de, D, T, const R: usize, const C: usize>(d: D) -> Result<[[T; C]; R], D::Error>
where
    D: Deserializer<'de>,
    T: Deserialize<'de>,
{
    let rows = Vec::<Vec<T>>::deserialize(d)?
        .into_iter()
        .map(exactly)
        .collect::<Result<Vec<[T; C]>, D::Error>>()?;
    exactly(rows)
}

#[cfg(test)]
mod tests {
    use serde::Deserialize;

    #[derive(Debug, Deserialize)]
    struct T {
        #[serde(deserialize_with = "super::array")]
        v: [f64; 3],
        #[serde(default, deserialize_with = "super::option_array")]
        o: Option<[f64; 2]>,
        #[serde(default, deserialize_with = "super::matrix")]
        m: [[f64; 2]; 2],
    }

    fn parse(s: &str) -> Result<T, String> {
        toml::from_str::<T>(s).map_err(|e| e.to_string())
    }

    #[test]
    fn arrays_must_have_exactly_their_length() {
        let t = parse("v = [1, 2, 3]\no = [4, 5]\nm = [[1, 2], [3, 4]]").unwrap();
        assert_eq!(
            (t.v, t.o, t.m),
            ([1.0, 2.0, 3.0], Some([4.0, 5.0]), [[1.0, 2.0], [3.0, 4.0]])
        );
        assert_eq!(parse("v = [1, 2, 3]").unwrap().o, None);
        for bad in [
            "v = [1, 2, 3, -5.0, nan]",
            "v = [1, 2]",
            "v = [1, 2, 3, \"x\"]",
            "v = [1, 2, 3]\no = [1, 2, 3]",
            "v = [1, 2, 3]\nm = [[1, 2], [3, 4], [5, 6]]",
            "v = [1, 2, 3]\nm = [[1, 2, 9], [3, 4]]",
        ] {
            let e = parse(bad).unwrap_err();
            assert!(
                e.contains("exactly") || e.contains("invalid type"),
                "{bad}: {e}"
            );
        }
    }
}
