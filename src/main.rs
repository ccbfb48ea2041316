fn main() -> anyhow::Result<()> {
    nfft::cli::main()
}
