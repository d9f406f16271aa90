//! ObjectService: registering versions, getting and listing objects, and
//! the errors of a bad polygon, radius, built-in name or unknown object.

use crate::common::*;
use crate::{clients, square, v};
use switchpush_proto::v1 as pb;
use tonic::Code;

#[tokio::test]
async fn objects_register_get_list() {
    let s = TestServer::start(true).await;
    let mut c = clients(&s).await;
    let v1 = step("register", c.objects.register_object(square("box", 0.1)))
        .await
        .unwrap()
        .into_inner();
    assert_eq!((v1.name.as_str(), v1.version, v1.builtin), ("box", 1, false));
    assert_eq!(v1.push_points.len(), 6);
    assert!((v1.area - 0.01).abs() < 1e-12);
    assert!(v1.h_derived);
    let v2 = step("register", c.objects.register_object(square("box", 0.12)))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(v2.version, 2);
    let got = step(
        "get",
        c.objects.get_object(pb::GetObjectRequest {
            name: "box".into(),
            version: 1,
        }),
    )
    .await
    .unwrap()
    .into_inner();
    assert_eq!(got, v1);
    let list = step("list", c.objects.list_objects(pb::ListObjectsRequest {}))
        .await
        .unwrap()
        .into_inner();
    let names: Vec<(&str, u32)> = list.objects.iter().map(|o| (o.name.as_str(), o.version)).collect();
    assert_eq!(
        names,
        vec![("L", 1), ("T", 1), ("box", 2), ("trapezoid", 1), ("triangle", 1)]
    );
    let t = list.objects.iter().find(|o| o.name == "T").unwrap();
    assert!(t.builtin);
    assert_eq!(
        t.push_points.iter().map(|p| p.id).collect::<Vec<_>>(),
        vec![1, 2, 3, 4, 5, 6]
    );

    let mut bad = square("bowtie", 0.1);
    bad.polygon = vec![v(0.0, 0.0), v(0.1, 0.1), v(0.1, 0.0), v(0.0, 0.1)];
    let e = step("register", c.objects.register_object(bad)).await.unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(e.message().starts_with("polygon:"), "{}", e.message());
    let mut bad = square("box", 0.1);
    bad.pusher_radius = Some(-1.0);
    let e = step("register", c.objects.register_object(bad)).await.unwrap_err();
    assert!(e.message().starts_with("pusher_radius:"), "{}", e.message());
    let e = step("register", c.objects.register_object(square("T", 0.1)))
        .await
        .unwrap_err();
    assert!(e.message().starts_with("name:"), "{}", e.message());
    let e = step(
        "get",
        c.objects.get_object(pb::GetObjectRequest {
            name: "hexagon".into(),
            version: 0,
        }),
    )
    .await
    .unwrap_err();
    assert_eq!(e.code(), Code::NotFound);
    assert!(e.message().contains("hexagon"));
    s.stop().await;
}
