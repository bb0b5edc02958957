//! A JSON value whose objects keep their keys in the order they were written (serde_json's `Value` sorts
//! them), so that a report edited as a value is written in the order of the struct it came from.

use serde::de::{Deserialize, Deserializer, MapAccess, SeqAccess, Visitor};
use serde::ser::{Serialize, SerializeMap, SerializeSeq, Serializer};

/// A JSON value with ordered objects.
#[derive(Debug, Clone, PartialEq)]
pub enum Ordered {
    /// A number, string, boolean or null.
    Leaf(serde_json::Value),
    /// An array.
    Seq(Vec<Ordered>),
    /// An object, its keys in order.
    Map(Vec<(String, Ordered)>),
}

impl Ordered {
    /// `value` (anything serializable) as an ordered value.
    ///
    /// # Errors
    /// The value does not serialize to JSON.
    pub fn of(value: &impl Serialize) -> serde_json::Result<Ordered> {
        serde_json::from_str(&serde_json::to_string(value)?)
    }

    /// The value at `path` (keys separated by `.`), if there is one.
    pub fn at_mut(&mut self, path: &str) -> Option<&mut Ordered> {
        let mut at = self;
        for key in path.split('.') {
            let Ordered::Map(entries) = at else {
                return None;
            };
            at = &mut entries.iter_mut().find(|(k, _)| k == key)?.1;
        }
        Some(at)
    }

    /// Adds `key` at the end of this object (nothing if it is not an object).
    pub fn push(&mut self, key: &str, value: Ordered) {
        if let Ordered::Map(entries) = self {
            entries.push((key.to_string(), value));
        }
    }
}

impl Serialize for Ordered {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Ordered::Leaf(v) => v.serialize(s),
            Ordered::Seq(items) => {
                let mut seq = s.serialize_seq(Some(items.len()))?;
                for i in items {
                    seq.serialize_element(i)?;
                }
                seq.end()
            }
            Ordered::Map(entries) => {
                let mut map = s.serialize_map(Some(entries.len()))?;
                for (k, v) in entries {
                    map.serialize_entry(k, v)?;
                }
                map.end()
            }
        }
    }
}

struct OrderedVisitor;

impl<'de> Visitor<'de> for OrderedVisitor {
    type Value = Ordered;

    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str("a JSON value")
    }
    fn visit_bool<E>(self, v: bool) -> Result<Ordered, E> {
        Ok(Ordered::Leaf(v.into()))
    }
    fn visit_i64<E>(self, v: i64) -> Result<Ordered, E> {
        Ok(Ordered::Leaf(v.into()))
    }
    fn visit_u64<E>(self, v: u64) -> Result<Ordered, E> {
        Ok(Ordered::Leaf(v.into()))
    }
    fn visit_f64<E>(self, v: f64) -> Result<Ordered, E> {
        Ok(Ordered::Leaf(v.into()))
    }
    fn visit_str<E>(self, v: &str) -> Result<Ordered, E> {
        Ok(Ordered::Leaf(v.into()))
    }
    fn visit_string<E>(self, v: String) -> Result<Ordered, E> {
        Ok(Ordered::Leaf(v.into()))
    }
    fn visit_unit<E>(self) -> Result<Ordered, E> {
        Ok(Ordered::Leaf(serde_json::Value::Null))
    }
    fn visit_none<E>(self) -> Result<Ordered, E> {
        Ok(Ordered::Leaf(serde_json::Value::Null))
    }
    fn visit_some<D: Deserializer<'de>>(self, d: D) -> Result<Ordered, D::Error> {
        Ordered::deserialize(d)
    }
    fn visit_seq<A: SeqAccess<'de>>(self, mut a: A) -> Result<Ordered, A::Error> {
        let mut items = Vec::new();
        while let Some(i) = a.next_element()? {
            items.push(i);
        }
        Ok(Ordered::Seq(items))
    }
    fn visit_map<A: MapAccess<'de>>(self, mut a: A) -> Result<Ordered, A::Error> {
        let mut entries = Vec::new();
        while let Some(e) = a.next_entry()? {
            entries.push(e);
        }
        Ok(Ordered::Map(entries))
    }
}

impl<'de> Deserialize<'de> for Ordered {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Ordered, D::Error> {
        d.deserialize_any(OrderedVisitor)
    }
}

#[cfg(test)]
mod tests {
    use super::Ordered;

    #[test]
    fn keys_keep_their_order_and_floats_their_bits() {
        let text = r#"{"z":1,"a":{"y":[0.1,null,true],"b":"s"},"m":-3}"#;
        let mut v: Ordered = serde_json::from_str(text).unwrap();
        assert_eq!(serde_json::to_string(&v).unwrap(), text);
        *v.at_mut("a.b").unwrap() = Ordered::Leaf(serde_json::Value::Null);
        v.push("n", Ordered::Leaf(2.into()));
        assert_eq!(
            serde_json::to_string(&v).unwrap(),
            r#"{"z":1,"a":{"y":[0.1,null,true],"b":null},"m":-3,"n":2}"#
        );
        assert!(v.at_mut("a.q").is_none());
    }
}
