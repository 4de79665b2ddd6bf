//! Prints the `bench conv` JSON line: `cargo run -p trav-net --release --example bench_conv -- plane 20000 16 32 1`.

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let case: trav_net::BenchCase = args.first().map_or("plane", String::as_str).parse()?;
    let num = |i: usize, d: usize| -> Result<usize, Box<dyn std::error::Error>> {
        Ok(args.get(i).map(|s| s.parse()).transpose()?.unwrap_or(d))
    };
    let report = trav_net::bench_conv(case, num(1, 20_000)?, num(2, 16)?, num(3, 32)?, num(4, 1)?)?;
    println!("{}", serde_json::to_string(&report)?);
    Ok(())
}
