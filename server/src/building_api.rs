//! The building's routes (commanders): the building, its storey height and place on the
//! earth, a floor plan per storey (upload, placement, image), entrances; and where a new
//! session starts.

use crate::AppState;
use crate::auth::Principal;
use crate::building::{
    self, BuildingSettings, BuildingView, Change, Changed, Entrance, MediaType, NewEntrance,
    PlacementRequest, PlanInfo,
};
use crate::error::{ApiError, ApiJson, ApiPath, ApiQuery};
use crate::positions::Projector;
use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::{DefaultBodyLimit, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::{delete, get, put};
use axum::{Json, Router};
use serde::Deserialize;
use strider_protocol::{Anchor, CreateSession, ErrorBody, NorthReference};

/// The building's routes; plan uploads take up to [`building::MAX_PLAN_BYTES`].
pub fn routes() -> Router<AppState> {
    Router::new()
        .route("/api/v1/building", get(get_building).put(put_building))
        .route(
            "/api/v1/building/plans/{floor}",
            put(put_plan)
                .delete(delete_plan)
                .layer(DefaultBodyLimit::max(building::MAX_PLAN_BYTES)),
        )
        .route("/api/v1/building/plans/{floor}/image", get(get_image))
        .route(
            "/api/v1/building/plans/{floor}/placement",
            put(put_placement),
        )
        .route(
            "/api/v1/building/entrances",
            axum::routing::post(post_entrance),
        )
        .route("/api/v1/building/entrances/{id}", delete(delete_entrance))
}

#[utoipa::path(
    get,
    path = "/api/v1/building",
    tag = "commander",
    summary = "The building: storey height, place on the earth, plans, entrances",
    security(("bearer" = [])),
    responses((status = 200, description = "The building", body = BuildingView)),
)]
pub(crate) async fn get_building(
    principal: Principal,
    State(state): State<AppState>,
) -> Result<Json<BuildingView>, ApiError> {
    principal.require_commander()?;
    Ok(Json(
        building::view(
            state.read.acquire().await?.conn(),
            state.hub.storey_height_m(),
        )
        .await?,
    ))
}

#[utoipa::path(
    put,
    path = "/api/v1/building",
    tag = "commander",
    summary = "Set the storey height and where the building lies on the earth",
    security(("bearer" = [])),
    request_body = BuildingSettings,
    responses(
        (status = 200, description = "The settings", body = BuildingSettings),
        (status = 422, description = "invalid-json (not of the schema), invalid-building (naming the field)", body = ErrorBody),
    ),
)]
pub(crate) async fn put_building(
    principal: Principal,
    State(state): State<AppState>,
    ApiJson(settings): ApiJson<BuildingSettings>,
) -> Result<Json<BuildingSettings>, ApiError> {
    principal.require_commander()?;
    settings.validate()?;
    match state
        .writer
        .building(Change::Settings(settings), state.clock.now_ms())
        .await?
    {
        Changed::Settings(s) => Ok(Json(s)),
        other => Err(unexpected(&other)),
    }
}

/// Query of `PUT /api/v1/building/plans/{floor}`.
#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
pub(crate) struct PlanQuery {
    /// The storey's name (default "floor N"): 1 to 64 bytes of printable text.
    #[param(min_length = 1, max_length = 64, pattern = "\\S")]
    name: Option<String>,
}

#[utoipa::path(
    put,
    path = "/api/v1/building/plans/{floor}",
    tag = "commander",
    summary = "Upload the plan of a storey: the image itself as the body",
    security(("bearer" = [])),
    params(("floor" = i32, Path, minimum = -20, maximum = 200, description = "The storey"), PlanQuery),
    request_body(description = "The image", content(
        (Vec<u8> = "image/png"),
        (Vec<u8> = "image/jpeg"),
        (String = "image/svg+xml"),
    )),
    responses(
        (status = 200, description = "The plan stored", body = PlanInfo),
        (status = 413, description = "rejected: larger than the plans' limit", body = ErrorBody),
        (status = 415, description = "rejected: not image/png, image/jpeg or image/svg+xml", body = ErrorBody),
        (status = 422, description = "invalid-plan (an image that cannot be read, or of no size), invalid-building (a floor outside -20 to 200, a name that cannot be one)", body = ErrorBody),
    ),
)]
pub(crate) async fn put_plan(
    principal: Principal,
    State(state): State<AppState>,
    ApiPath(floor): ApiPath<i32>,
    ApiQuery(query): ApiQuery<PlanQuery>,
    headers: HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> Result<(StatusCode, Json<PlanInfo>), ApiError> {
    principal.require_commander()?;
    // a body past the plans' limit (or one that broke off) is answered in JSON like the rest
    let body = body.map_err(|e| match e.status() {
        StatusCode::PAYLOAD_TOO_LARGE => building::too_large(),
        status => ApiError::Rejected {
            status,
            message: e.body_text(),
        },
    })?;
    building::check_floor(floor)?;
    let name = query.name.unwrap_or_else(|| format!("floor {floor}"));
    building::check_name(&name)?;
    let content_type = headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("");
    let media_type = MediaType::parse(content_type).ok_or_else(|| ApiError::Rejected {
        status: StatusCode::UNSUPPORTED_MEDIA_TYPE,
        message: format!("a plan is image/png, image/jpeg or image/svg+xml, not {content_type:?}"),
    })?;
    let size = building::image_size(media_type, &body)?;
    let change = Change::Plan {
        floor,
        name,
        media_type,
        size,
        image: body.to_vec(),
    };
    match state.writer.building(change, state.clock.now_ms()).await? {
        Changed::Plan(p) => {
            tracing::info!(floor, bytes = p.bytes, "floor plan stored");
            Ok((StatusCode::OK, Json(p)))
        }
        other => Err(unexpected(&other)),
    }
}

#[utoipa::path(
    put,
    path = "/api/v1/building/plans/{floor}/placement",
    tag = "commander",
    summary = "Place a plan in the building frame: scale, rotation and origin, or two points",
    security(("bearer" = [])),
    params(("floor" = i32, Path, minimum = -20, maximum = 200, description = "The storey")),
    request_body = PlacementRequest,
    responses(
        (status = 200, description = "The plan placed", body = PlanInfo),
        (status = 404, description = "not-found: the storey has no plan", body = ErrorBody),
        (status = 422, description = "invalid-json (not of the schema), invalid-building (naming the field, or two points that place nothing)", body = ErrorBody),
    ),
)]
pub(crate) async fn put_placement(
    principal: Principal,
    State(state): State<AppState>,
    ApiPath(floor): ApiPath<i32>,
    ApiJson(request): ApiJson<PlacementRequest>,
) -> Result<Json<PlanInfo>, ApiError> {
    principal.require_commander()?;
    let placement = request.placement()?;
    match state
        .writer
        .building(Change::Place { floor, placement }, state.clock.now_ms())
        .await?
    {
        Changed::Plan(p) => Ok(Json(p)),
        other => Err(unexpected(&other)),
    }
}

#[utoipa::path(
    delete,
    path = "/api/v1/building/plans/{floor}",
    tag = "commander",
    summary = "Remove the plan of a storey",
    security(("bearer" = [])),
    params(("floor" = i32, Path, minimum = -20, maximum = 200, description = "The storey")),
    responses(
        (status = 204, description = "Removed"),
        (status = 404, description = "not-found: the storey has no plan", body = ErrorBody),
    ),
)]
pub(crate) async fn delete_plan(
    principal: Principal,
    State(state): State<AppState>,
    ApiPath(floor): ApiPath<i32>,
) -> Result<StatusCode, ApiError> {
    principal.require_commander()?;
    state
        .writer
        .building(Change::RemovePlan(floor), state.clock.now_ms())
        .await?;
    Ok(StatusCode::NO_CONTENT)
}

#[utoipa::path(
    get,
    path = "/api/v1/building/plans/{floor}/image",
    tag = "commander",
    summary = "The plan's image",
    security(("bearer" = [])),
    params(("floor" = i32, Path, minimum = -20, maximum = 200, description = "The storey"), ("If-None-Match" = Option<String>, Header, description = "The ETag of a copy held")),
    responses(
        (status = 200, description = "The image", headers(("ETag" = String)), content(
            (Vec<u8> = "image/png"),
            (Vec<u8> = "image/jpeg"),
            (String = "image/svg+xml"),
        )),
        (status = 304, description = "Not modified: the copy held is current", headers(("ETag" = String))),
        (status = 404, description = "not-found: the storey has no plan", body = ErrorBody),
    ),
)]
pub(crate) async fn get_image(
    principal: Principal,
    State(state): State<AppState>,
    ApiPath(floor): ApiPath<i32>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    principal.require_commander()?;
    let (media, bytes, version) = building::image(state.read.acquire().await?.conn(), floor)
        .await?
        .ok_or_else(|| ApiError::NotFound(format!("floor {floor} has no plan")))?;
    let etag = format!("\"plan-{floor}-{version}\"");
    let fresh = headers
        .get(header::IF_NONE_MATCH)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v == etag);
    let mut answer = if fresh {
        StatusCode::NOT_MODIFIED.into_response()
    } else {
        ([(header::CONTENT_TYPE, media.as_str())], bytes).into_response()
    };
    let h = answer.headers_mut();
    if let Ok(v) = HeaderValue::from_str(&etag) {
        h.insert(header::ETAG, v);
    }
    h.insert(
        header::CACHE_CONTROL,
        HeaderValue::from_static("private, no-cache"),
    );
    h.insert(
        header::X_CONTENT_TYPE_OPTIONS,
        HeaderValue::from_static("nosniff"),
    );
    // an SVG opened on its own runs nothing and loads nothing
    h.insert(
        header::CONTENT_SECURITY_POLICY,
        HeaderValue::from_static("default-src 'none'; style-src 'unsafe-inline'; sandbox"),
    );
    Ok(answer)
}

#[utoipa::path(
    post,
    path = "/api/v1/building/entrances",
    tag = "commander",
    summary = "Add an entrance: a named start point",
    security(("bearer" = [])),
    request_body = NewEntrance,
    responses(
        (status = 201, description = "The entrance", body = Entrance),
        (status = 409, description = "name-taken", body = ErrorBody),
        (status = 422, description = "invalid-json (not of the schema), invalid-building (naming the field)", body = ErrorBody),
    ),
)]
pub(crate) async fn post_entrance(
    principal: Principal,
    State(state): State<AppState>,
    ApiJson(entrance): ApiJson<NewEntrance>,
) -> Result<(StatusCode, Json<Entrance>), ApiError> {
    principal.require_commander()?;
    entrance.validate()?;
    match state
        .writer
        .building(Change::AddEntrance(entrance), state.clock.now_ms())
        .await?
    {
        Changed::Entrance(e) => Ok((StatusCode::CREATED, Json(e))),
        other => Err(unexpected(&other)),
    }
}

#[utoipa::path(
    delete,
    path = "/api/v1/building/entrances/{id}",
    tag = "commander",
    summary = "Remove an entrance",
    security(("bearer" = [])),
    params(("id" = i64, Path, description = "The entrance's id")),
    responses(
        (status = 204, description = "Removed"),
        (status = 404, description = "not-found: no such entrance", body = ErrorBody),
    ),
)]
pub(crate) async fn delete_entrance(
    principal: Principal,
    State(state): State<AppState>,
    ApiPath(id): ApiPath<i64>,
) -> Result<StatusCode, ApiError> {
    principal.require_commander()?;
    state
        .writer
        .building(Change::RemoveEntrance(id), state.clock.now_ms())
        .await?;
    Ok(StatusCode::NO_CONTENT)
}

fn unexpected(changed: &Changed) -> ApiError {
    ApiError::Internal(format!("the writer answered {changed:?}"))
}

/// The anchor of a session started at `entrance`: its point and floor; its rotation turns
/// the session's north into the building's: for a true-north session, minus the
/// building's bearing (0 when not placed on the earth); for a session whose heading is
/// relative to its start, the way one faces going in.
pub async fn entrance_anchor(
    state: &AppState,
    name: &str,
    north: NorthReference,
) -> Result<Anchor, ApiError> {
    let e = building::entrance(state.read.acquire().await?.conn(), name)
        .await?
        .ok_or_else(|| {
            ApiError::unprocessable(
                "unknown-entrance",
                format!("the building has no entrance named {name:?}"),
            )
        })?;
    let rotation_deg = match north {
        NorthReference::InitialHeading => e.heading_deg,
        NorthReference::True => building_rotation(state).await?.map_or(0.0, |r| -r),
    };
    Ok(Anchor {
        north_m: e.north_m,
        east_m: e.east_m,
        up_m: e.up_m,
        rotation_deg,
        floor: e.floor,
        lat: None,
        lon: None,
    })
}

async fn building_rotation(state: &AppState) -> Result<Option<f64>, ApiError> {
    Ok(building::settings(state.read.acquire().await?.conn())
        .await?
        .and_then(|s| s.geo)
        .map(|g| g.rotation_deg))
}

/// Where a new session of `request`'s responder starts: at the entrance it names; else
/// where the responder's latest session ended (its position, floor and frame, so that the
/// trail goes on), else at the building's origin (turned from true north into the
/// building's frame when the building is placed on the earth).
pub async fn start_anchor(state: &AppState, request: &CreateSession) -> Result<Anchor, ApiError> {
    if let Some(name) = &request.entrance {
        return entrance_anchor(state, name, request.north).await;
    }
    if let Some(last) = state.hub.responder(request.responder.as_str()) {
        let p = last.position;
        let (lat, lon) = Projector::new(last.anchor, state.hub.storey_height_m())
            .lat_lon(&p)
            .map_or((None, None), |(lat, lon)| (Some(lat), Some(lon)));
        return Ok(Anchor {
            north_m: p.north_m,
            east_m: p.east_m,
            up_m: p.up_m,
            rotation_deg: last.anchor.rotation_deg,
            floor: p.floor,
            lat,
            lon,
        });
    }
    let rotation_deg = match request.north {
        NorthReference::True => building_rotation(state).await?.map_or(0.0, |r| -r),
        NorthReference::InitialHeading => 0.0,
    };
    Ok(Anchor {
        rotation_deg,
        ..Anchor::default()
    })
}
