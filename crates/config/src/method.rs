//! The learning methods.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

/// A learning method, spelled in configs, sweep files and the store as [`Method::as_str`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// Behaviour cloning.
    Bc,
    /// BMIL: backwards model + backwards traces (the paper's Algorithm 1).
    Bmil,
    /// The forwards-model ablation of BMIL (the paper's Table 2).
    BmilFwd,
    /// VINS (Luo et al. 2020), the value-based baseline.
    Vins,
}

impl Method {
    /// Every method, in the order tables list them.
    pub const ALL: [Method; 4] = [Method::Bc, Method::Bmil, Method::BmilFwd, Method::Vins];

    pub fn as_str(self) -> &'static str {
        match self {
            Method::Bc => "bc",
            Method::Bmil => "bmil",
            Method::BmilFwd => "bmil-fwd",
            Method::Vins => "vins",
        }
    }

    /// The known spellings, for messages.
    pub fn known() -> String {
        Self::ALL.map(Method::as_str).join(", ")
    }
}

impl fmt::Display for Method {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A name that is not a method.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown method '{name}'; known: {}", Method::known())]
pub struct UnknownMethod {
    pub name: String,
}

impl FromStr for Method {
    type Err = UnknownMethod;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Method::ALL
            .into_iter()
            .find(|m| m.as_str() == s)
            .ok_or_else(|| UnknownMethod {
                name: s.to_string(),
            })
    }
}

/// Parses every name; the error names the first that is not a method.
pub fn parse_all<S: AsRef<str>>(names: &[S]) -> Result<Vec<Method>, UnknownMethod> {
    names.iter().map(|n| n.as_ref().parse()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spellings_round_trip_through_serde_and_from_str() {
        for m in Method::ALL {
            assert_eq!(m.as_str().parse::<Method>(), Ok(m));
            let json = format!("\"{}\"", m.as_str());
            let via_serde: Method = serde_json_like(&json);
            assert_eq!(via_serde, m);
        }
        let e = "bmil_fwd".parse::<Method>().expect_err("not a method");
        assert!(e.to_string().contains("bmil-fwd"), "{e}");
        assert_eq!(parse_all(&["bc", "nope"]).expect_err("nope").name, "nope");
    }

    fn serde_json_like(quoted: &str) -> Method {
        #[derive(Deserialize)]
        struct W {
            m: Method,
        }
        let w: W = toml::from_str(&format!("m = {quoted}")).expect("toml");
        w.m
    }
}
