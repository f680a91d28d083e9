pub(crate) fn run(_a: BenchArgs) -> anyhow::Result<()> {
    Ok(())
}
#[derive(clap::Args)]
pub(crate) struct BenchArgs {}
