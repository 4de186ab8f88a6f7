//! The compute device of the page. WebGPU when the browser has an adapter, else burn's CPU
//! backend (flex) compiled to wasm: slower, but the page works everywhere.

use super::{ErrorKind, js_error};
use burn::tensor::Device;
use wasm_bindgen::prelude::*;

/// The compute device the page reconstructs on: burn's WebGPU backend, or its CPU backend
/// (flex compiled to wasm) where the browser has no WebGPU adapter.
#[wasm_bindgen]
pub struct Engine {
    pub(crate) device: Device,
    backend: &'static str,
    detail: String,
    /// Largest buffer the device takes: the adapter's storage-binding limit on WebGPU; on the
    /// CPU, a share of wasm32's 4 GiB memory.
    pub(crate) max_buffer_bytes: u64,
}

/// On the CPU backend one tensor may use this much of the wasm heap.
const CPU_MAX_BUFFER_BYTES: u64 = 1 << 30;

#[wasm_bindgen]
impl Engine {
    /// "webgpu" or "cpu".
    pub fn backend(&self) -> String {
        self.backend.to_string()
    }

    /// The adapter, or why WebGPU is not used.
    pub fn detail(&self) -> String {
        self.detail.clone()
    }
}

/// Starts the compute device: WebGPU if `prefer_webgpu` and the browser has an adapter,
/// otherwise the CPU backend (never fails: the CPU is always there).
#[wasm_bindgen]
pub async fn create_engine(prefer_webgpu: bool) -> Engine {
    let reason = if !prefer_webgpu {
        "the CPU backend was requested".to_string()
    } else if !wgpu::util::is_browser_webgpu_supported().await {
        "this browser exposes no WebGPU adapter".to_string()
    } else {
        match Device::wgpu_options().init_with_setup_async().await {
            Ok((device, setup)) => {
                let info = setup.adapter.get_info();
                let limits = setup.device.limits();
                let max_buffer_bytes = limits
                    .max_storage_buffer_binding_size
                    .min(limits.max_buffer_size);
                let mut detail = info.name.clone();
                if !info.driver.is_empty() {
                    detail = format!("{detail} ({})", info.driver);
                }
                if detail.trim().is_empty() {
                    detail = format!("{:?} adapter", info.device_type);
                }
                return Engine {
                    device,
                    backend: "webgpu",
                    detail,
                    max_buffer_bytes,
                };
            }
            Err(e) => format!("WebGPU failed to start: {e}"),
        }
    };
    Engine {
        device: Device::flex(),
        backend: "cpu",
        detail: reason,
        max_buffer_bytes: CPU_MAX_BUFFER_BYTES,
    }
}

/// A device failure as the page reports it.
pub(crate) fn backend_error(e: impl std::fmt::Display) -> JsValue {
    js_error(ErrorKind::Backend, e)
}
