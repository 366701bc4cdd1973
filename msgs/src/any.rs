//! [`AnyMessage`]: a message of any type the channel table uses, as one Rust type, so that
//! publishers, the MCAP logger and replay are built by looping over the table instead of
//! naming each type. It serialises exactly as the message it holds (the same CDR bytes), and
//! [`AnyMessage::visit_type`] hands a type name to code generic over the message type (a
//! typed DDS reader, say).

use serde::Serialize;

use crate::cdr::{from_cdr, to_cdr};
use crate::types::{
    Clock, DiagnosticArray, FluidPressure, Log, Range, RelativeHumidity, Temperature, TwistStamped,
    WrenchStamped,
};
use crate::{MsgsError, RosMessage};

/// Code generic over a message type, run for a type known only by name.
pub trait TypeVisitor {
    type Output;
    fn visit<M: RosMessage + Into<AnyMessage>>(self) -> Self::Output;
}

macro_rules! any_message {
    ($($ty:ident),* $(,)?) => {
        /// One message of a type of the channel table.
        #[derive(Debug, Clone, PartialEq, Serialize)]
        #[serde(untagged)]
        pub enum AnyMessage {
            $($ty($ty),)*
        }

        impl AnyMessage {
            /// Every type it can hold.
            pub const TYPE_NAMES: &'static [&'static str] = &[$(<$ty as RosMessage>::TYPE_NAME,)*];

            /// The full type name (`pkg/msg/Type`) of the message it holds.
            pub fn type_name(&self) -> &'static str {
                match self {
                    $(AnyMessage::$ty(_) => <$ty as RosMessage>::TYPE_NAME,)*
                }
            }

            /// Decodes wire bytes of type `type_name`.
            pub fn from_cdr(type_name: &str, bytes: &[u8]) -> Result<AnyMessage, MsgsError> {
                $(if type_name == <$ty as RosMessage>::TYPE_NAME {
                    return Ok(AnyMessage::$ty(from_cdr::<$ty>(bytes)?));
                })*
                Err(MsgsError::UnknownType(type_name.to_string()))
            }

            /// Runs `visitor` for the type named `type_name`; `None` for a type it cannot hold.
            pub fn visit_type<V: TypeVisitor>(type_name: &str, visitor: V) -> Option<V::Output> {
                $(if type_name == <$ty as RosMessage>::TYPE_NAME {
                    return Some(visitor.visit::<$ty>());
                })*
                None
            }
        }

        $(
            impl From<$ty> for AnyMessage {
                fn from(m: $ty) -> AnyMessage {
                    AnyMessage::$ty(m)
                }
            }

            impl TryFrom<AnyMessage> for $ty {
                type Error = AnyMessage;

                fn try_from(m: AnyMessage) -> Result<$ty, AnyMessage> {
                    match m {
                        AnyMessage::$ty(inner) => Ok(inner),
                        #[allow(unreachable_patterns)]
                        other => Err(other),
                    }
                }
            }
        )*
    };
}

any_message!(
    TwistStamped,
    Range,
    WrenchStamped,
    FluidPressure,
    RelativeHumidity,
    Temperature,
    Clock,
    DiagnosticArray,
    Log,
);

impl AnyMessage {
    /// Its wire bytes: those of the message it holds.
    pub fn to_cdr(&self) -> Result<Vec<u8>, MsgsError> {
        to_cdr(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::channels::CHANNELS;
    use crate::types::{Header, Time, Vector3, Wrench};

    #[test]
    fn every_type_of_the_table_is_covered() {
        for c in CHANNELS {
            assert!(
                AnyMessage::TYPE_NAMES.contains(&c.type_name),
                "{}",
                c.type_name
            );
        }
    }

    #[test]
    fn bytes_are_those_of_the_message_it_holds_and_decode_back() {
        let m = WrenchStamped {
            header: Header::new(Time::from_ns(1_500_000_001), "sheartwin_annulus"),
            wrench: Wrench {
                force: Vector3 {
                    x: -0.0,
                    y: 1e-300,
                    z: 12.5,
                },
                torque: Vector3 {
                    x: f64::MIN_POSITIVE,
                    y: 0.0,
                    z: -3.25,
                },
            },
        };
        let any = AnyMessage::from(m.clone());
        assert_eq!(any.type_name(), WrenchStamped::TYPE_NAME);
        let bytes = any.to_cdr().unwrap();
        assert_eq!(bytes, to_cdr(&m).unwrap());
        let back = AnyMessage::from_cdr(WrenchStamped::TYPE_NAME, &bytes).unwrap();
        assert_eq!(WrenchStamped::try_from(back).unwrap(), m);
        assert!(AnyMessage::from_cdr("std_msgs/msg/String", &bytes).is_err());
        assert!(Range::try_from(any).is_err());
    }

    #[test]
    fn a_visitor_runs_for_the_named_type() {
        struct Name;
        impl TypeVisitor for Name {
            type Output = &'static str;
            fn visit<M: RosMessage + Into<AnyMessage>>(self) -> &'static str {
                M::TYPE_NAME
            }
        }
        for name in AnyMessage::TYPE_NAMES {
            assert_eq!(AnyMessage::visit_type(name, Name), Some(*name));
        }
        assert_eq!(AnyMessage::visit_type("pkg/msg/Nope", Name), None);
    }
}
