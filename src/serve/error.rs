//! What a request that fails is answered with: a status and
//! `{"error": "..."}` naming the problem.

use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};

use crate::query::QueryError;

/// A failed request: its status, the message, and for 503 the
/// `Retry-After` seconds.
#[derive(Debug, Clone, PartialEq)]
pub struct ApiError {
    pub status: StatusCode,
    pub message: String,
    pub retry_after: Option<u32>,
}

impl ApiError {
    pub fn new(status: StatusCode, message: impl Into<String>) -> Self {
        ApiError {
            status,
            message: message.into(),
            retry_after: None,
        }
    }

    /// 400: the request itself is wrong (a parameter, the body).
    pub fn bad(message: impl Into<String>) -> Self {
        Self::new(StatusCode::BAD_REQUEST, message)
    }

    /// 503 with `Retry-After`: busy, try again shortly.
    pub fn busy(message: impl Into<String>) -> Self {
        ApiError {
            retry_after: Some(1),
            ..Self::new(StatusCode::SERVICE_UNAVAILABLE, message)
        }
    }

    /// 500: our fault; the message still says what failed.
    pub fn internal(message: impl Into<String>) -> Self {
        Self::new(StatusCode::INTERNAL_SERVER_ERROR, message)
    }

    /// A failed query in the server's words: what the client can change
    /// (the box, the search method, verification of an index without
    /// silhouettes) is 4xx, naming the parameter; the rest is 500. (Unknown
    /// categories are refused before the query runs: `http::check_category`.)
    pub fn from_query(e: QueryError) -> Self {
        use crate::index::SearchError;
        match e {
            QueryError::Pose(p) => Self::from_pose(p),
            QueryError::Search(SearchError::NoGraph { .. }) => Self::bad(
                "search=hnsw: this index has no HNSW graphs (built without --hnsw); use search=exact",
            ),
            QueryError::NoSilhouettes { .. } => Self::bad(
                "verify: this index has no silhouettes (built before them or with --no-silhouettes)",
            ),
            e @ QueryError::NoMask { .. } => {
                Self::new(StatusCode::UNPROCESSABLE_ENTITY, e.to_string())
            }
            QueryError::NoReranker => Self::bad(
                "refine renders online: this server was started without a depth network",
            ),
            e => Self::internal(e.to_string()),
        }
    }

    /// A failed pose estimate: a box that cannot be framed (or a box or
    /// camera `pose::input` refuses) is 400, PnP
    /// failing on this crop 422, the network failing 500.
    pub fn from_pose(e: crate::pose::estimate::PoseError) -> Self {
        use crate::pose::estimate::PoseError;
        match e {
            PoseError::Box(m) => Self::bad(format!("box: {m}")),
            PoseError::Refused(e) => Self::bad(e.to_string()),
            e @ PoseError::Pnp(_) => Self::new(StatusCode::UNPROCESSABLE_ENTITY, e.to_string()),
            e => Self::internal(e.to_string()),
        }
    }
}

impl std::fmt::Display for ApiError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.status.as_u16(), self.message)
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let body = serde_json::json!({ "error": self.message });
        let mut r = super::http::json_response(self.status, &body);
        if let Some(s) = self.retry_after {
            r.headers_mut()
                .insert(header::RETRY_AFTER, HeaderValue::from(s));
        }
        r
    }
}
