//! HTTPS and WSS: the server's certificate and key, read from PEM files at start and read
//! again by [`Tls::reload`] (the binary calls it on SIGHUP), so that a renewed certificate
//! is served without a restart. A reload that fails keeps the certificate in use.
//! rustls with the *ring* provider (no C toolchain beyond a compiler, and it builds for
//! ARM); HTTP/1.1 only, offered by ALPN.

use rustls::ServerConfig;
use rustls_pki_types::pem::PemObject;
use rustls_pki_types::{CertificateDer, PrivateKeyDer};
use std::path::{Path, PathBuf};
use std::sync::{Arc, RwLock};
use tokio_rustls::TlsAcceptor;

/// Why a certificate or key could not be used.
#[derive(Debug, thiserror::Error)]
pub enum TlsError {
    /// The certificate file could not be read or holds no certificate.
    #[error("the TLS certificate {path}: {reason}")]
    Cert {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// The key file could not be read or holds no private key.
    #[error("the TLS key {path}: {reason}")]
    Key {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// rustls refused the pair (most often: the key is not the certificate's).
    #[error("the TLS certificate {cert} and key {key} do not make a usable pair: {reason}")]
    Pair {
        /// The certificate file.
        cert: PathBuf,
        /// The key file.
        key: PathBuf,
        /// rustls's reason.
        reason: String,
    },
}

/// The certificate and key files, and the configuration made of them.
#[derive(Debug)]
pub struct Tls {
    cert: PathBuf,
    key: PathBuf,
    current: RwLock<Arc<ServerConfig>>,
}

impl Tls {
    /// Reads the certificate chain (PEM, the server's first) and its private key (PEM:
    /// PKCS#8, PKCS#1 or SEC1).
    pub fn load(cert: &Path, key: &Path) -> Result<Self, TlsError> {
        let config = read(cert, key)?;
        Ok(Self {
            cert: cert.to_owned(),
            key: key.to_owned(),
            current: RwLock::new(Arc::new(config)),
        })
    }

    /// Reads the files again; on success new connections get the new certificate (open
    /// ones keep theirs), on failure nothing changes.
    pub fn reload(&self) -> Result<(), TlsError> {
        let config = read(&self.cert, &self.key)?;
        *self.current.write().unwrap_or_else(|p| p.into_inner()) = Arc::new(config);
        Ok(())
    }

    /// The acceptor for the next connection.
    pub(crate) fn acceptor(&self) -> TlsAcceptor {
        let config = self.current.read().unwrap_or_else(|p| p.into_inner());
        TlsAcceptor::from(Arc::clone(&config))
    }
}

fn read(cert: &Path, key: &Path) -> Result<ServerConfig, TlsError> {
    let cert_error = |reason: String| TlsError::Cert {
        path: cert.to_owned(),
        reason,
    };
    let chain: Vec<CertificateDer<'static>> = CertificateDer::pem_file_iter(cert)
        .map_err(|e| cert_error(e.to_string()))?
        .collect::<Result<_, _>>()
        .map_err(|e| cert_error(e.to_string()))?;
    if chain.is_empty() {
        return Err(cert_error("no CERTIFICATE block in the file".into()));
    }
    let key_der = PrivateKeyDer::from_pem_file(key).map_err(|e| TlsError::Key {
        path: key.to_owned(),
        reason: e.to_string(),
    })?;
    let provider = provider();
    let pair_error = |e: rustls::Error| TlsError::Pair {
        cert: cert.to_owned(),
        key: key.to_owned(),
        reason: e.to_string(),
    };
    let mut config = ServerConfig::builder_with_provider(provider)
        .with_safe_default_protocol_versions()
        .map_err(pair_error)?
        .with_no_client_auth()
        .with_single_cert(chain, key_der)
        .map_err(pair_error)?;
    config.alpn_protocols = vec![b"http/1.1".to_vec()];
    Ok(config)
}

/// The crypto provider of the server's TLS and of `healthcheck`: ring, as reqwest 0.12
/// (the agent's client) uses; it cross-builds for ARM with a C compiler alone. rustls
/// marks it deprecated for want of post-quantum key exchange, which only the aws-lc-rs
/// provider has.
pub fn provider() -> Arc<rustls::crypto::CryptoProvider> {
    #[allow(deprecated)]
    Arc::new(rustls::crypto::ring::default_provider())
}

/// A throwaway certificate authority and a server certificate it signed, as PEM: for the
/// demo, for tests, and for a first try before an incident's own PKI is in place.
#[derive(Debug, Clone)]
pub struct SelfSigned {
    /// The authority's certificate: what an agent's `--ca-cert` names.
    pub ca_pem: String,
    /// The server's certificate, then the authority's (the chain the server sends).
    pub cert_pem: String,
    /// The server's private key (PKCS#8).
    pub key_pem: String,
}

/// How long a throwaway authority is valid: five years.
pub const CA_VALIDITY: time::Duration = time::Duration::days(5 * 365);

/// How long a server certificate it signs is valid: 397 days, the most browsers take
/// from a public authority (make a new one with `tls-cert` and send SIGHUP).
pub const CERT_VALIDITY: time::Duration = time::Duration::days(397);

/// Makes a CA named `ca_name` and a certificate for the DNS names or IP addresses `names`,
/// for TLS servers only (extended key usage serverAuth), both valid from an hour ago (a
/// client whose clock is a little behind) for [`CA_VALIDITY`] and [`CERT_VALIDITY`].
pub fn self_signed(ca_name: &str, names: &[String]) -> Result<SelfSigned, rcgen::Error> {
    use rcgen::{
        BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, KeyPair,
        KeyUsagePurpose,
    };
    let from = time::OffsetDateTime::now_utc() - time::Duration::HOUR;
    let mut ca = CertificateParams::new(Vec::<String>::new())?;
    ca.distinguished_name.push(DnType::CommonName, ca_name);
    ca.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    ca.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
    ca.not_before = from;
    ca.not_after = from + CA_VALIDITY;
    let ca_key = KeyPair::generate()?;
    let ca_cert = ca.self_signed(&ca_key)?;
    let mut leaf = CertificateParams::new(names.to_vec())?;
    leaf.distinguished_name.push(
        DnType::CommonName,
        names.first().map_or("strider-server", String::as_str),
    );
    leaf.key_usages = vec![KeyUsagePurpose::DigitalSignature];
    leaf.extended_key_usages = vec![ExtendedKeyUsagePurpose::ServerAuth];
    leaf.not_before = from;
    leaf.not_after = from + CERT_VALIDITY;
    let leaf_key = KeyPair::generate()?;
    let issuer = rcgen::Issuer::new(ca, ca_key);
    let leaf_cert = leaf.signed_by(&leaf_key, &issuer)?;
    Ok(SelfSigned {
        ca_pem: ca_cert.pem(),
        cert_pem: format!("{}{}", leaf_cert.pem(), ca_cert.pem()),
        key_pem: leaf_key.serialize_pem(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_self_signed_pair_loads_and_a_wrong_key_or_an_empty_file_is_named() {
        let dir = tempfile::tempdir().expect("temp dir");
        let one = self_signed("Test CA", &["localhost".into()]).expect("certs");
        let other = self_signed("Other CA", &["localhost".into()]).expect("certs");
        let write = |name: &str, text: &str| {
            let p = dir.path().join(name);
            std::fs::write(&p, text).expect("write");
            p
        };
        let (cert, key) = (
            write("cert.pem", &one.cert_pem),
            write("key.pem", &one.key_pem),
        );
        let tls = Tls::load(&cert, &key).expect("loads");
        // another key: refused, and a reload keeps what was served
        write("key.pem", &other.key_pem);
        let e = tls.reload().expect_err("not the certificate's key");
        assert!(matches!(e, TlsError::Pair { .. }), "{e}");
        let empty = write("empty.pem", "");
        let e = Tls::load(&empty, &key).expect_err("no certificate");
        assert!(e.to_string().contains("empty.pem"), "{e}");
        let e = Tls::load(&cert, &empty).expect_err("no key");
        assert!(matches!(e, TlsError::Key { .. }), "{e}");
        write("key.pem", &one.key_pem);
        tls.reload().expect("the right key again");
    }

    #[test]
    fn the_certificate_is_for_servers_and_expires_after_397_days() {
        use rustls::client::danger::ServerCertVerifier;
        let made = self_signed("Test CA", &["localhost".into()]).expect("certs");
        let ders = |pem: &str| -> Vec<CertificateDer<'static>> {
            CertificateDer::pem_slice_iter(pem.as_bytes())
                .collect::<Result<_, _>>()
                .expect("PEM")
        };
        let (chain, ca) = (ders(&made.cert_pem), ders(&made.ca_pem));
        // extended key usage serverAuth (1.3.6.1.5.5.7.3.1), in DER
        let server_auth = [0x06, 0x08, 0x2b, 0x06, 0x01, 0x05, 0x05, 0x07, 0x03, 0x01];
        assert!(chain[0].windows(10).any(|w| w == server_auth));
        assert!(!ca[0].windows(10).any(|w| w == server_auth));
        let mut roots = rustls::RootCertStore::empty();
        roots.add(ca[0].clone()).expect("a root");
        let verifier = rustls::client::WebPkiServerVerifier::builder_with_provider(
            std::sync::Arc::new(roots),
            provider(),
        )
        .build()
        .expect("a verifier");
        let name = rustls_pki_types::ServerName::try_from("localhost").expect("a name");
        let at = |days: u64| {
            rustls_pki_types::UnixTime::since_unix_epoch(
                std::time::SystemTime::now()
                    .duration_since(std::time::UNIX_EPOCH)
                    .expect("after 1970")
                    + std::time::Duration::from_secs(days * 86_400),
            )
        };
        let verify =
            |days| verifier.verify_server_cert(&chain[0], &chain[1..], &name, &[], at(days));
        verify(0).expect("valid now");
        verify(396).expect("valid for 396 days");
        let e = verify(398).expect_err("expired after 397 days");
        assert!(e.to_string().contains("expired"), "{e}");
    }
}
