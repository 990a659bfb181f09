//! The views list (views.json, and the `views` metadata of every file).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let p = std::path::Path::new("views.json");
        if let Ok(views) = geoid_core::io::views::parse_view_list(p, text) {
            let _ = geoid_core::io::views::check_unique_names(p, &views);
        }
        let _ = geoid_core::io::views::parse_views(p, Some(text), 2, 8, 6);
    }
});
