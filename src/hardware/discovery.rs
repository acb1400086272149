//! Which network interfaces the live ROS 2 adapter's DDS participant may use, from the robot
//! file's `topics.interfaces`, else ROS 2's own switches as rcl reads them: `ROS_LOCALHOST_ONLY=1`
//! (Humble's; deprecated in Jazzy but still prevailing), else `ROS_AUTOMATIC_DISCOVERY_RANGE`
//! (Jazzy's).

use crate::error::{Error, Result};
use std::net::{IpAddr, Ipv4Addr};

/// A local network interface: its name and one of its addresses.
#[derive(Clone, Debug, PartialEq)]
pub struct Interface {
    /// OS name (`lo`, `eth0`).
    pub name: String,
    /// One of its addresses.
    pub ip: IpAddr,
}

/// Where DDS may discover and talk.
#[derive(Clone, Debug, PartialEq)]
pub enum DiscoveryRange {
    /// Every interface (the DDS default).
    All,
    /// Only these local addresses (loopback only is `[127.0.0.1]`).
    Only(Vec<IpAddr>),
}

impl DiscoveryRange {
    /// The range of a localhost-only participant.
    pub fn localhost() -> Self {
        DiscoveryRange::Only(vec![IpAddr::V4(Ipv4Addr::LOCALHOST)])
    }
}

/// The range for `interfaces` (names or addresses, from the robot file; empty: not set), else
/// the environment as read by `env`; `local` lists this machine's interfaces.
pub fn discovery_range(
    interfaces: &[String],
    env: impl Fn(&str) -> Option<String>,
    local: &[Interface],
) -> Result<DiscoveryRange> {
    if !interfaces.is_empty() {
        let mut ips = vec![];
        for want in interfaces {
            let found: Vec<IpAddr> = match want.parse::<IpAddr>() {
                Ok(ip) if local.iter().any(|i| i.ip == ip) => vec![ip],
                Ok(ip) => {
                    return Err(Error::invalid(
                        "topics.interfaces",
                        format!("{ip} is not an address of this machine ({})", names(local)),
                    ))
                }
                Err(_) => local
                    .iter()
                    .filter(|i| &i.name == want && i.ip.is_ipv4())
                    .map(|i| i.ip)
                    .collect(),
            };
            if found.is_empty() {
                return Err(Error::invalid(
                    "topics.interfaces",
                    format!(
                        "{want:?} is neither an IPv4 interface nor an address of this machine \
                         ({})",
                        names(local)
                    ),
                ));
            }
            ips.extend(found);
        }
        ips.dedup();
        return Ok(DiscoveryRange::Only(ips));
    }
    // As rcl reads them: ROS_LOCALHOST_ONLY=1, though deprecated in Jazzy, prevails.
    const LOCAL_ONLY: &str = "ROS_LOCALHOST_ONLY";
    match env(LOCAL_ONLY).as_deref().map(str::trim) {
        None | Some("") | Some("0") => {}
        Some("1") => return Ok(DiscoveryRange::localhost()),
        Some(v) => {
            return Err(Error::invalid(
                LOCAL_ONLY,
                format!("{v:?}: expected 0 or 1"),
            ))
        }
    }
    const RANGE: &str = "ROS_AUTOMATIC_DISCOVERY_RANGE";
    match env(RANGE).as_deref().map(str::trim) {
        None | Some("") | Some("SYSTEM_DEFAULT") | Some("SUBNET") => Ok(DiscoveryRange::All),
        Some("LOCALHOST") => Ok(DiscoveryRange::localhost()),
        Some("OFF") => Err(Error::invalid(
            RANGE,
            "OFF: discovery is off, so the adapter cannot find the arm's driver (use \
             LOCALHOST to stay on this machine)",
        )),
        Some(v) => Err(Error::invalid(
            RANGE,
            format!("{v:?}: expected SUBNET, LOCALHOST, OFF or SYSTEM_DEFAULT"),
        )),
    }
}

/// This machine's network interfaces (IPv4 and IPv6 addresses).
#[cfg(feature = "ros2")]
pub fn local_interfaces() -> Vec<Interface> {
    netdev::get_interfaces()
        .into_iter()
        .flat_map(|i| {
            let v4 = i.ipv4.iter().map(|n| IpAddr::V4(n.addr()));
            let v6 = i.ipv6.iter().map(|n| IpAddr::V6(n.addr()));
            let ips: Vec<IpAddr> = v4.chain(v6).collect();
            ips.into_iter().map(move |ip| Interface {
                name: i.name.clone(),
                ip,
            })
        })
        .collect()
}

/// A ROS 2 context on `domain` whose DDS participant stays within `range`: multicast joins and
/// sends, and the locators it advertises, only on those addresses. With loopback only, peers
/// on this machine are found by unicast discovery to 127.0.0.1. (RustDDS still binds its
/// sockets to the wildcard address.)
#[cfg(feature = "ros2")]
pub fn participant(domain: u16, range: &DiscoveryRange) -> Result<ros2_client::Context> {
    let mut b = ros2_client::dds::rustdds::DomainParticipantBuilder::new(domain);
    if let DiscoveryRange::Only(ips) = range {
        b = b.with_only_networks(ips.clone()).same_host_loopback(true);
    }
    let what = format!("joining DDS domain {domain}");
    let dp = b.build().map_err(|e| super::ros2::ros_err(&what, e))?;
    ros2_client::Context::from_domain_participant(dp).map_err(|e| super::ros2::ros_err(&what, e))
}

fn names(local: &[Interface]) -> String {
    let v: Vec<String> = local
        .iter()
        .map(|i| format!("{} {}", i.name, i.ip))
        .collect();
    format!("this machine has: {}", v.join(", "))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn local() -> Vec<Interface> {
        vec![
            Interface {
                name: "lo".into(),
                ip: "127.0.0.1".parse().unwrap(),
            },
            Interface {
                name: "eth0".into(),
                ip: "192.0.2.2".parse().unwrap(),
            },
            Interface {
                name: "eth0".into(),
                ip: "fd00::2".parse().unwrap(),
            },
        ]
    }

    fn env<'a>(vars: &'a [(&'a str, &'a str)]) -> impl Fn(&str) -> Option<String> + 'a {
        move |k| {
            vars.iter()
                .find(|(n, _)| *n == k)
                .map(|(_, v)| v.to_string())
        }
    }

    #[test]
    fn robot_file_interfaces_win_over_the_environment() {
        let r = discovery_range(
            &["eth0".into()],
            env(&[("ROS_LOCALHOST_ONLY", "1")]),
            &local(),
        );
        assert_eq!(
            r.unwrap(),
            DiscoveryRange::Only(vec!["192.0.2.2".parse().unwrap()])
        );
        let r = discovery_range(&["127.0.0.1".into()], env(&[]), &local());
        assert_eq!(r.unwrap(), DiscoveryRange::localhost());
    }

    #[test]
    fn ros_switches_as_jazzy_and_humble_read_them() {
        let range = |vars: &[(&str, &str)]| discovery_range(&[], env(vars), &local());
        assert_eq!(range(&[]).unwrap(), DiscoveryRange::All);
        let jazzy = [("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")];
        assert_eq!(range(&jazzy).unwrap(), DiscoveryRange::localhost());
        let humble = [("ROS_LOCALHOST_ONLY", "1")];
        assert_eq!(range(&humble).unwrap(), DiscoveryRange::localhost());
        // Humble's switch, when on, prevails over Jazzy's range (as in rcl).
        let both = [
            ("ROS_AUTOMATIC_DISCOVERY_RANGE", "SUBNET"),
            ("ROS_LOCALHOST_ONLY", "1"),
        ];
        assert_eq!(range(&both).unwrap(), DiscoveryRange::localhost());
        let both = [
            ("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST"),
            ("ROS_LOCALHOST_ONLY", "0"),
        ];
        assert_eq!(range(&both).unwrap(), DiscoveryRange::localhost());
        assert_eq!(
            range(&[("ROS_LOCALHOST_ONLY", "0")]).unwrap(),
            DiscoveryRange::All
        );
    }

    #[test]
    fn bad_values_are_named() {
        let e = discovery_range(&[], env(&[("ROS_LOCALHOST_ONLY", "yes")]), &local());
        assert!(e.unwrap_err().to_string().contains("ROS_LOCALHOST_ONLY"));
        let e = discovery_range(
            &[],
            env(&[("ROS_AUTOMATIC_DISCOVERY_RANGE", "OFF")]),
            &local(),
        );
        assert!(e.unwrap_err().to_string().contains("LOCALHOST"));
        let e = discovery_range(
            &[],
            env(&[("ROS_AUTOMATIC_DISCOVERY_RANGE", "local")]),
            &local(),
        );
        assert!(e.unwrap_err().to_string().contains("\"local\""));
        let e = discovery_range(&["wlan0".into()], env(&[]), &local());
        let e = e.unwrap_err().to_string();
        assert!(e.contains("wlan0") && e.contains("eth0 192.0.2.2"), "{e}");
        let e = discovery_range(&["10.1.1.1".into()], env(&[]), &local());
        assert!(e.unwrap_err().to_string().contains("10.1.1.1"));
    }
}
