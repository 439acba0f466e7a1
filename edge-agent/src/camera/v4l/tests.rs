//! Unit tests of the V4L2 source; none needs a camera.

use super::*;

/// RGB of one YUYV pixel pair with equal lumas.
fn rgb_of(y: u8, u: u8, v: u8) -> [u8; 3] {
    let mut out = Vec::new();
    yuyv_to_rgb(&[y, u, y, v], 2, 1, &mut out);
    assert_eq!(out[..3], out[3..]);
    [out[0], out[1], out[2]]
}

fn assert_near(got: [u8; 3], want: [u8; 3]) {
    let ok = got.iter().zip(want).all(|(&g, w)| g.abs_diff(w) <= 1);
    assert!(ok, "got {got:?}, want {want:?} ±1");
}

#[test]
fn yuyv_primaries_bt601_limited() {
    assert_near(rgb_of(81, 90, 240), [255, 0, 0]);
    assert_near(rgb_of(145, 54, 34), [0, 255, 0]);
    assert_near(rgb_of(41, 240, 110), [0, 0, 255]);
    assert_eq!(rgb_of(16, 128, 128), [0, 0, 0]);
    assert_eq!(rgb_of(235, 128, 128), [255, 255, 255]);
    assert_eq!(rgb_of(126, 128, 128), [128, 128, 128]);
    assert_eq!(rgb_of(0, 128, 128), [0, 0, 0], "below black clips");
}

#[test]
fn yuyv_pair_shares_chroma_and_rows_are_independent() {
    let src = [16, 128, 235, 128, 81, 90, 81, 240];
    let mut out = Vec::new();
    yuyv_to_rgb(&src, 2, 2, &mut out);
    assert_eq!(out[..6], [0, 0, 0, 255, 255, 255]);
    assert_near([out[6], out[7], out[8]], [255, 0, 0]);
    yuyv_to_gray(&src, 2, 2, &mut out);
    assert_eq!(out, [16, 235, 81, 81]);
}

#[test]
fn rgb_luma_and_padded_rows() {
    assert_eq!(luma(&[255, 255, 255]), 255);
    assert_eq!(luma(&[255, 0, 0]), 77);
    let mut config = cfg();
    config.width = 2;
    config.height = 2;
    config.format = PixelFormat::Gray8;
    // 2 pixels = 4 bytes per row, plus 4 bytes of driver padding.
    let buf = [10, 128, 20, 128, 9, 9, 9, 9, 30, 128, 40, 128];
    assert_eq!(
        convert(Source::Yuyv, &config, &buf, 8).unwrap(),
        [10, 20, 30, 40]
    );
    assert!(convert(Source::Yuyv, &config, &buf[..11], 8).is_err());
    let grey = [1, 2, 9, 3, 4, 9];
    let rgb = [1, 1, 1, 2, 2, 2, 3, 3, 3, 4, 4, 4];
    config.format = PixelFormat::Rgb8;
    assert_eq!(convert(Source::Grey, &config, &grey, 3).unwrap(), rgb);
    config.format = PixelFormat::Gray8;
    assert_eq!(
        convert(Source::Rgb24, &config, &rgb, 6).unwrap(),
        [1, 2, 3, 4]
    );
}

#[test]
fn mjpeg_without_huffman_tables_decodes() {
    let img = image::RgbImage::from_pixel(16, 16, image::Rgb([200, 100, 50]));
    let mut jpeg = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 95)
        .encode_image(&img)
        .unwrap();
    // Drop every DHT (FFC4) segment before start-of-scan, as MJPG cameras do.
    let (mut i, mut out) = (2, jpeg[..2].to_vec());
    while jpeg[i + 1] != 0xDA {
        let len = usize::from(u16::from_be_bytes([jpeg[i + 2], jpeg[i + 3]]));
        if jpeg[i + 1] != 0xC4 {
            out.extend_from_slice(&jpeg[i..i + 2 + len]);
        }
        i += 2 + len;
    }
    out.extend_from_slice(&jpeg[i..]);
    assert!(out.len() < jpeg.len(), "test JPEG had no DHT to strip");
    assert!(
        image::load_from_memory(&out).is_err(),
        "stripped JPEG must need the fix"
    );
    let rgb = decode_mjpeg(&out, 16, 16, PixelFormat::Rgb8).unwrap();
    assert_near([rgb[0], rgb[1], rgb[2]], [200, 100, 50]);
    assert!(
        decode_mjpeg(&out, 32, 16, PixelFormat::Gray8)
            .unwrap_err()
            .contains("32x16")
    );
    assert!(decode_mjpeg(&[1, 2, 3], 16, 16, PixelFormat::Rgb8).is_err());
}

fn cfg() -> V4lConfig {
    V4lConfig {
        device: PathBuf::from("/dev/video-does-not-exist"),
        width: 640,
        height: 480,
        format: PixelFormat::Rgb8,
        fps: Some(30),
        exposure_us: Some(5_000),
    }
}

#[test]
fn validate_names_the_bad_field() {
    assert!(cfg().validate().is_ok());
    let cases = [
        ("`width` = 15", V4lConfig { width: 15, ..cfg() }),
        (
            "`width` = 4097",
            V4lConfig {
                width: 4097,
                ..cfg()
            },
        ),
        ("`height` = 0", V4lConfig { height: 0, ..cfg() }),
        (
            "`fps` = 0",
            V4lConfig {
                fps: Some(0),
                ..cfg()
            },
        ),
        (
            "`fps` = 241",
            V4lConfig {
                fps: Some(241),
                ..cfg()
            },
        ),
        (
            "`exposure_us` = 0",
            V4lConfig {
                exposure_us: Some(0),
                ..cfg()
            },
        ),
        (
            "`exposure_us` = 100001",
            V4lConfig {
                exposure_us: Some(100_001),
                ..cfg()
            },
        ),
    ];
    for (want, config) in cases {
        let msg = config.validate().unwrap_err().to_string();
        assert!(msg.contains(want), "{msg:?} should contain {want:?}");
    }
    let mut c = cfg();
    (c.fps, c.exposure_us) = (None, None);
    assert!(c.validate().is_ok());
}

#[test]
fn missing_device_is_unreadable_and_names_path() {
    let err = V4lCamera::open(cfg()).err().expect("open must fail");
    assert!(matches!(err, CameraError::Unreadable { .. }), "{err:?}");
    let msg = err.to_string();
    assert!(msg.contains("/dev/video-does-not-exist"), "{msg}");
    assert!(msg.contains("cannot open"), "{msg}");
}

#[test]
fn non_v4l_file_is_unreadable() {
    let err = V4lCamera::open(V4lConfig {
        device: "/dev/null".into(),
        ..cfg()
    })
    .err();
    let msg = err.expect("open must fail").to_string();
    assert!(msg.starts_with("/dev/null: "), "{msg}");
}
