//! `hipponav certs --out DIR`: a local CA, a server and a client certificate for
//! the Zenoh bridge on a lab network (docs/remote.md). The keys are written
//! readable by the owner only; nothing is overwritten.
use std::path::PathBuf;

/// Create a lab CA, a bridge (server) certificate and a client certificate.
#[derive(clap::Args)]
#[command(after_help = "Examples:
  hipponav certs --out certs
  hipponav certs --out certs --host nuc.lab --host 192.168.1.20 --client laptop

Writes ca.pem, ca.key, server.pem, server.key, client.pem, client.key into DIR.
The server certificate is valid for localhost, 127.0.0.1 and every --host: the
name or address clients put in tls/HOST:PORT. Keep ca.key private (it signs
new certificates). Then set [zenoh] tls = { cert, key, ca, mutual } in the
manifest (docs/remote.md).")]
pub struct Args {
    /// Directory to create the files in (created; must not hold them already).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Another host name or IP address of the bridge (repeatable).
    #[arg(long = "host", value_name = "NAME")]
    pub hosts: Vec<String>,
    /// Common name of the client certificate.
    #[arg(long, default_value = "hipponav-client")]
    pub client: String,
}

pub fn main(a: Args) -> anyhow::Result<()> {
    let mut hosts = vec!["localhost".to_string(), "127.0.0.1".to_string()];
    for h in a.hosts {
        if !hosts.contains(&h) {
            hosts.push(h);
        }
    }
    let files = bus::zenoh::secure::write_lab_certs(&a.out, &hosts, &a.client)
        .map_err(|e| runtime::exit::permanent(anyhow::anyhow!("{e}")))?;
    for f in files {
        println!("{}", f.display());
    }
    println!("server certificate valid for: {}", hosts.join(", "));
    Ok(())
}
