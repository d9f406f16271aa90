//! Object calls: registering (and previewing) an object, reading and
//! listing its versions, and the cache of built objects the other calls
//! resolve their objects through.

use super::{Api, lock};
use crate::convert;
use crate::error::{ApiError, echo};
use crate::store::{StoreError, StoredObject};
use crate::types::{ObjectList, ObjectVersion, RegisterObject};
use std::sync::Arc;
use switchpush_core::Object;
use tonic::Code;

impl Api {
    /// An object version and its core object (cached: versions are immutable).
    pub(super) async fn object_at(&self, name: &str, version: u32) -> Result<Arc<(StoredObject, Object)>, StoreError> {
        if version != 0
            && let Some(hit) = lock(&self.objects).get(&(name.to_string(), version))
        {
            return Ok(hit.clone());
        }
        let stored = self.store.object(name, version).await?;
        let key = (stored.name.clone(), stored.version);
        if let Some(hit) = lock(&self.objects).get(&key) {
            return Ok(hit.clone());
        }
        let object = Object::from_spec(&stored.spec).map_err(|e| StoreError::Corrupt {
            what: "object spec",
            message: e.to_string(),
        })?;
        let entry = Arc::new((stored, object));
        lock(&self.objects).insert(key, entry.clone());
        Ok(entry)
    }

    /// Resolves an object named in a spec: unknown names and versions are
    /// invalid arguments of `prefix.object` / `prefix.object_version`.
    pub(super) async fn spec_object(
        &self,
        prefix: &str,
        name: &str,
        version: u32,
    ) -> Result<Arc<(StoredObject, Object)>, ApiError> {
        if name.is_empty() {
            return Err(ApiError::invalid(format!("{prefix}.object"), "required"));
        }
        match self.object_at(name, version).await {
            Ok(o) => Ok(o),
            Err(StoreError::NotFound { field: "name", .. }) => Err(ApiError::invalid(
                format!("{prefix}.object"),
                format!("unknown object {}", echo(name)),
            )),
            Err(StoreError::NotFound { .. }) => Err(ApiError::invalid(
                format!("{prefix}.object_version"),
                format!("object {} has no version {version}", echo(name)),
            )),
            Err(e) => Err(e.into()),
        }
    }

    /// The object a registration would build, checked as
    /// [`Api::register_object`] checks it, without storing anything: the
    /// dashboard's preview. Its version is 0.
    pub fn preview_object(&self, req: &RegisterObject) -> Result<ObjectVersion, ApiError> {
        if !crate::store::valid_name(&req.name) {
            return Err(ApiError::invalid(
                "name",
                format!(
                    "must be 1 to 64 letters, digits, '-', '_' or '.', got {}",
                    echo(&req.name)
                ),
            ));
        }
        let object = checked_object(req)?;
        let spec = object.to_spec();
        let stored = crate::store::StoredObject {
            name: req.name.clone(),
            version: 0,
            spec,
            builtin: false,
            created_unix_ms: 0,
        };
        Ok(convert::object_version(&stored, &object))
    }

    pub async fn register_object(&self, req: &RegisterObject) -> Result<ObjectVersion, ApiError> {
        let object = checked_object(req)?;
        // Store the normalised spec (CoM, push points resolved), so a version
        // is rebuilt identically whatever the generator does later.
        let stored = self.store.register_object(&object.to_spec()).await?;
        // Answer with the object rebuilt from what was stored, as every later
        // read is (given push points are re-projected onto the boundary, which
        // can move them by rounding).
        let o = self.object_at(&stored.name, stored.version).await?;
        Ok(convert::object_version(&o.0, &o.1))
    }

    pub async fn get_object(&self, name: &str, version: u32) -> Result<ObjectVersion, ApiError> {
        if name.is_empty() {
            return Err(ApiError::invalid("name", "required"));
        }
        let o = self.object_at(name, version).await?;
        Ok(convert::object_version(&o.0, &o.1))
    }

    pub async fn list_objects(&self) -> Result<ObjectList, ApiError> {
        let mut objects = Vec::new();
        for s in self.store.list_objects().await? {
            let o = self.object_at(&s.name, s.version).await?;
            objects.push(convert::object_version(&o.0, &o.1));
        }
        Ok(ObjectList { objects })
    }
}

/// A registration's object, checked: not a built-in's name, push points
/// given or generated (not both), and a footprint, CoM, h and points that
/// core accepts.
fn checked_object(req: &RegisterObject) -> Result<Object, ApiError> {
    if switchpush_core::object::builtin_names()
        .iter()
        .any(|b| b.eq_ignore_ascii_case(&req.name))
    {
        return Err(ApiError::invalid(
            "name",
            format!("{} is a built-in object and cannot be re-registered", echo(&req.name)),
        ));
    }
    if !req.push_points.is_empty() && req.generate_push_points != 0 {
        return Err(ApiError::invalid(
            "generate_push_points",
            "give either push_points or generate_push_points, not both",
        ));
    }
    let spec = convert::register_spec(req);
    Object::from_spec(&spec).map_err(|e| ApiError::from_prefixed(Code::InvalidArgument, "", &e.to_string()))
}
