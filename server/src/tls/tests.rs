use std::path::Path;
use std::sync::Arc;

use rcgen::{CertificateParams, KeyPair};

use super::*;

/// A self-signed certificate and its key, PEM.
fn self_signed() -> (String, String) {
    let key = KeyPair::generate().unwrap();
    let cert = CertificateParams::new(vec!["localhost".to_string()])
        .unwrap()
        .self_signed(&key)
        .unwrap();
    (cert.pem(), key.serialize_pem())
}

fn files(dir: &Path, cert: &str, key: &str) -> TlsConfig {
    std::fs::write(dir.join("c.pem"), cert).unwrap();
    std::fs::write(dir.join("k.pem"), key).unwrap();
    TlsConfig {
        cert: dir.join("c.pem"),
        key: dir.join("k.pem"),
        client_ca: None,
        require_client_cert: false,
    }
}

#[test]
fn both_listeners_get_a_configuration_with_their_protocol() {
    let dir = tempfile::tempdir().unwrap();
    let (cert, key) = self_signed();
    let tls = Tls::load(&files(dir.path(), &cert, &key)).unwrap();
    assert_eq!(
        tls.current(Side::Rest).alpn_protocols,
        vec![b"http/1.1".to_vec()]
    );
    assert_eq!(tls.current(Side::Grpc).alpn_protocols, vec![b"h2".to_vec()]);
}

#[test]
fn errors_name_the_setting_and_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let (cert, key) = self_signed();
    let mut config = files(dir.path(), &cert, &key);
    config.cert = dir.path().join("missing.pem");
    let e = Tls::load(&config).unwrap_err().to_string();
    assert!(
        e.starts_with("tls.cert `") && e.contains("missing.pem"),
        "{e}"
    );

    let config = files(dir.path(), "not a certificate", &key);
    let e = Tls::load(&config).unwrap_err().to_string();
    assert!(
        e.contains("tls.cert") && e.contains("no PEM certificate"),
        "{e}"
    );

    // A key that is not the certificate's.
    let (_, other_key) = self_signed();
    let e = Tls::load(&files(dir.path(), &cert, &other_key))
        .unwrap_err()
        .to_string();
    assert!(e.starts_with("tls:"), "{e}");

    let mut config = files(dir.path(), &cert, &key);
    config.client_ca = Some(dir.path().join("no-ca.pem"));
    let e = Tls::load(&config).unwrap_err().to_string();
    assert!(e.starts_with("tls.client_ca `"), "{e}");
}

#[test]
fn a_failed_reload_keeps_the_old_certificates_and_a_good_one_replaces_them() {
    let dir = tempfile::tempdir().unwrap();
    let (cert, key) = self_signed();
    let config = files(dir.path(), &cert, &key);
    let tls = Tls::load(&config).unwrap();
    let first = tls.current(Side::Grpc);

    std::fs::write(&config.cert, "garbage").unwrap();
    assert!(tls.reload().is_err());
    assert!(
        Arc::ptr_eq(&first, &tls.current(Side::Grpc)),
        "the old one stays"
    );

    let (cert, key) = self_signed();
    files(dir.path(), &cert, &key);
    tls.reload().unwrap();
    assert!(!Arc::ptr_eq(&first, &tls.current(Side::Grpc)));
    assert!(!Arc::ptr_eq(&first, &tls.current(Side::Rest)));
}
