fn main() {
    for a in std::env::args().skip(1) {
        let t = std::time::Instant::now();
        match brickcast_formats::load(&a, &Default::default(), &brickcast_formats::no_progress) {
            Ok((v, r)) => println!("{a}: {:?} sp {:?} range {:?} fmt {} dtype {} read {} skipped {} notes {:?} {:.2}s\n  wfv {:?}", v.dims(), v.spacing(), v.value_range(), r.format, r.dtype, r.files_read, r.files_skipped.len(), r.notes, t.elapsed().as_secs_f64(), v.world_from_voxel().m),
            Err(e) => println!("{a}: ERROR {e}"),
        }
    }
}
