//! The stateless evaluation worker. Until the bus lands it only reports what it would serve.

fn main() -> anyhow::Result<()> {
    anyhow::bail!("the worker serves evaluations over Zenoh, which is not built yet (issue 4)")
}
