use super::*;

#[test]
fn link_specs_parse_and_bad_ones_name_what_is_wrong() {
    assert_eq!(
        "tcp://127.0.0.1:7000".parse::<LinkSpec>(),
        Ok(LinkSpec::Tcp("127.0.0.1:7000".into()))
    );
    assert_eq!(
        "serial:/dev/ttyUSB0".parse::<LinkSpec>(),
        Ok(LinkSpec::Serial {
            path: "/dev/ttyUSB0".into(),
            baud: DEFAULT_BAUD
        })
    );
    assert_eq!(
        "serial:/dev/ttyS1?baud=9600".parse::<LinkSpec>(),
        Ok(LinkSpec::Serial {
            path: "/dev/ttyS1".into(),
            baud: 9600
        })
    );
    let e = "serial:/dev/ttyS1?baud=fast"
        .parse::<LinkSpec>()
        .unwrap_err();
    assert!(e.contains("baud=N"), "{e}");
    let e = "serial:?baud=9600".parse::<LinkSpec>().unwrap_err();
    assert!(e.contains("path is empty"), "{e}");
    let e = "tcp://nohost".parse::<LinkSpec>().unwrap_err();
    assert!(e.contains("tcp://HOST:PORT"), "{e}");
    let e = "udp://x:1".parse::<LinkSpec>().unwrap_err();
    assert!(e.contains("serial:/dev/PATH"), "{e}");
}

#[test]
fn a_link_spec_prints_as_typed_and_an_error_chain_keeps_every_cause() {
    for text in ["tcp://127.0.0.1:7000", "serial:/dev/ttyS1?baud=9600"] {
        assert_eq!(text.parse::<LinkSpec>().unwrap().to_string(), text);
    }
    let error = DaemonError::Link {
        link: "tcp://127.0.0.1:1".into(),
        source: std::io::Error::other("connection refused"),
    };
    let text = error_chain(&error);
    assert!(
        text.contains("tcp://127.0.0.1:1") && text.ends_with(": connection refused"),
        "{text}"
    );
}

#[tokio::test]
async fn a_missing_serial_device_is_a_link_error_naming_it() {
    let spec: LinkSpec = "serial:/dev/robust-no-such-tty".parse().unwrap();
    let Err(e) = open_link(&spec).await else {
        panic!("opened a missing device");
    };
    assert!(e.to_string().contains("robust-no-such-tty"), "{e}");
}
