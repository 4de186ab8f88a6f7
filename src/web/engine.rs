//! The compute device of the page: burn's WebGPU backend on a real GPU, else burn's CPU backend
//! (flex) compiled to wasm, which works everywhere.
//!
//! The choice is made here, once, by one rule ([`software_rasteriser`]): a WebGPU adapter that
//! is a software rasteriser (SwiftShader, llvmpipe, lavapipe, softpipe, the Microsoft Basic
//! Render Driver) or that the browser marks as its fallback adapter runs the pipeline far slower
//! than the CPU backend (a real CT: 106 s on SwiftShader, 3 s on the CPU), so the automatic
//! choice takes the CPU there and says why. The page may force either backend
//! ([`BackendChoice`]).

use super::{ErrorKind, js_error};
use burn::tensor::Device;
use js_sys::{Function, Object, Promise, Reflect};
use wasm_bindgen::JsCast;
use wasm_bindgen::prelude::*;
use wasm_bindgen_futures::JsFuture;

/// Which backend the page asks for (its `?backend=` parameter).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BackendChoice {
    /// WebGPU on a real GPU, the CPU on a software or fallback adapter or without an adapter.
    Auto,
    /// WebGPU whenever the browser has an adapter, even a software one; the CPU otherwise.
    WebGpu,
    /// The CPU backend, WebGPU not even asked for.
    Cpu,
}

impl BackendChoice {
    /// The choice as JS passes it: `"auto"`, `"webgpu"`, `"cpu"`, `undefined`/`null`/`""`
    /// (auto); for callers of the older boolean signature, `true` is auto and `false` the CPU.
    pub fn from_js(value: &JsValue) -> Result<Self, JsValue> {
        if value.is_undefined() || value.is_null() {
            return Ok(Self::Auto);
        }
        if let Some(prefer_webgpu) = value.as_bool() {
            return Ok(if prefer_webgpu { Self::Auto } else { Self::Cpu });
        }
        match value.as_string().as_deref().map(str::trim) {
            Some("" | "auto") => Ok(Self::Auto),
            Some("webgpu") => Ok(Self::WebGpu),
            Some("cpu") => Ok(Self::Cpu),
            _ => Err(js_error(
                ErrorKind::Argument,
                format!("unknown backend {value:?}: expected \"auto\", \"webgpu\" or \"cpu\""),
            )),
        }
    }

    /// `"auto"`, `"webgpu"` or `"cpu"`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Auto => "auto",
            Self::WebGpu => "webgpu",
            Self::Cpu => "cpu",
        }
    }
}

/// What the browser says about a WebGPU adapter (`GPUAdapter.info`, `isFallbackAdapter`),
/// completed by what wgpu reports of it (name, driver, `DeviceType::Cpu`).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct AdapterFacts {
    /// `GPUAdapterInfo.vendor` (e.g. "google", "nvidia").
    pub vendor: String,
    /// `GPUAdapterInfo.architecture` (e.g. "swiftshader", "ampere").
    pub architecture: String,
    /// `GPUAdapterInfo.device`.
    pub device: String,
    /// `GPUAdapterInfo.description`, or wgpu's adapter name (often empty in browsers).
    pub description: String,
    /// wgpu's driver and driver info (empty in browsers).
    pub driver: String,
    /// `GPUAdapterInfo.isFallbackAdapter` (or the older `GPUAdapter.isFallbackAdapter`), or
    /// wgpu's `DeviceType::Cpu`.
    pub fallback: bool,
}

impl AdapterFacts {
    /// Reads a `GPUAdapterInfo`-like object (`{vendor, architecture, device, description,
    /// isFallbackAdapter}`); missing fields are empty / false.
    pub fn from_info(info: &JsValue) -> Self {
        Self {
            vendor: js_string(info, "vendor"),
            architecture: js_string(info, "architecture"),
            device: js_string(info, "device"),
            description: js_string(info, "description"),
            driver: String::new(),
            fallback: js_bool(info, "isFallbackAdapter"),
        }
    }

    /// Adds what wgpu says of the same adapter once the device is up.
    fn merge_wgpu(&mut self, info: &wgpu::AdapterInfo) {
        if self.description.trim().is_empty() {
            self.description = info.name.clone();
        }
        let driver = [info.driver.as_str(), info.driver_info.as_str()]
            .into_iter()
            .filter(|s| !s.trim().is_empty())
            .collect::<Vec<_>>()
            .join(" ");
        if !driver.is_empty() {
            self.driver = driver;
        }
        self.fallback |= info.device_type == wgpu::DeviceType::Cpu;
    }

    /// The adapter in words: its description, else vendor, architecture and device, else
    /// "an unnamed WebGPU adapter".
    pub fn label(&self) -> String {
        let mut label = self.description.trim().to_string();
        if label.is_empty() {
            label = [&self.vendor, &self.architecture, &self.device]
                .iter()
                .map(|s| s.trim())
                .filter(|s| !s.is_empty())
                .collect::<Vec<_>>()
                .join(" ");
        }
        if label.is_empty() {
            label = "an unnamed WebGPU adapter".to_string();
        }
        if !self.driver.trim().is_empty() {
            label = format!("{label} ({})", self.driver.trim());
        }
        label
    }
}

/// Software rasterisers, found in any of the adapter's strings (case-insensitive), and their
/// names as the page shows them.
const SOFTWARE_RASTERISERS: &[(&str, &str)] = &[
    ("swiftshader", "SwiftShader"),
    ("llvmpipe", "llvmpipe"),
    ("lavapipe", "lavapipe"),
    ("softpipe", "softpipe"),
    ("basic render driver", "Microsoft Basic Render Driver"),
];

/// The rule of the backend choice: `Some(name)` when the adapter is a software rasteriser (a
/// name of [`SOFTWARE_RASTERISERS`] in its vendor, architecture, device, description or
/// driver) or a fallback adapter (`isFallbackAdapter`, wgpu's `DeviceType::Cpu`; named
/// "fallback adapter" when no known name says more); `None` for a real GPU.
pub fn software_rasteriser(facts: &AdapterFacts) -> Option<String> {
    let text = [
        &facts.vendor,
        &facts.architecture,
        &facts.device,
        &facts.description,
        &facts.driver,
    ]
    .iter()
    .map(|s| s.to_lowercase())
    .collect::<Vec<_>>()
    .join(" ");
    SOFTWARE_RASTERISERS
        .iter()
        .find(|(needle, _)| text.contains(needle))
        .map(|(_, name)| name.to_string())
        .or_else(|| facts.fallback.then(|| "fallback adapter".to_string()))
}

/// [`software_rasteriser`] for JS: given a `GPUAdapterInfo` (or an object with its fields), the
/// software rasteriser's name, or `undefined` for a real GPU.
#[wasm_bindgen]
pub fn software_adapter(info: JsValue) -> Option<String> {
    software_rasteriser(&AdapterFacts::from_info(&info))
}

/// The compute device the page reconstructs on: burn's WebGPU backend, or its CPU backend
/// (flex compiled to wasm).
#[wasm_bindgen]
pub struct Engine {
    pub(crate) device: Device,
    backend: &'static str,
    requested: BackendChoice,
    detail: String,
    adapter: Option<String>,
    software: Option<String>,
    /// Largest buffer the device takes: the adapter's storage-binding limit on WebGPU; on the
    /// CPU, a share of wasm32's 4 GiB memory.
    pub(crate) max_buffer_bytes: u64,
}

/// On the CPU backend one tensor may use this much of the wasm heap.
const CPU_MAX_BUFFER_BYTES: u64 = 1 << 30;

#[wasm_bindgen]
impl Engine {
    /// "webgpu" or "cpu": where the reconstruction runs.
    pub fn backend(&self) -> String {
        self.backend.to_string()
    }

    /// Which backend was asked for: "auto", "webgpu" or "cpu".
    pub fn requested(&self) -> String {
        self.requested.name().to_string()
    }

    /// Why this backend runs, in a sentence for the page: the adapter, or why WebGPU is not
    /// used (no adapter, a software rasteriser, a failed start, the CPU requested).
    pub fn detail(&self) -> String {
        self.detail.clone()
    }

    /// The browser's WebGPU adapter in words (also when the CPU runs), or `undefined` when
    /// there is none (or it was not asked for).
    pub fn adapter(&self) -> Option<String> {
        self.adapter.clone()
    }

    /// The software rasteriser's name when the adapter is one (also when the CPU runs because
    /// of it), else `undefined`.
    pub fn software_adapter(&self) -> Option<String> {
        self.software.clone()
    }
}

impl Engine {
    fn cpu(requested: BackendChoice, detail: String, facts: Option<&AdapterFacts>) -> Self {
        Engine {
            device: Device::flex(),
            backend: "cpu",
            requested,
            detail,
            adapter: facts.map(AdapterFacts::label),
            software: facts.and_then(software_rasteriser),
            max_buffer_bytes: CPU_MAX_BUFFER_BYTES,
        }
    }
}

/// Starts the compute device (never fails for a valid `backend`: the CPU is always there).
///
/// `backend` is a [`BackendChoice`]: `"auto"` (or `undefined`) takes WebGPU on a real GPU and
/// the CPU on a software or fallback adapter ([`software_rasteriser`]) or without one;
/// `"webgpu"` takes WebGPU whenever there is an adapter; `"cpu"` the CPU. `detail()` says why.
/// Throws an `ArgumentError` for any other value.
#[wasm_bindgen]
pub async fn create_engine(backend: JsValue) -> Result<Engine, JsValue> {
    let requested = BackendChoice::from_js(&backend)?;
    if requested == BackendChoice::Cpu {
        return Ok(Engine::cpu(
            requested,
            "the CPU backend was requested".to_string(),
            None,
        ));
    }
    let asked = if requested == BackendChoice::WebGpu {
        "WebGPU was requested, but "
    } else {
        ""
    };
    let mut facts = match browser_adapter().await {
        Ok(Some(facts)) => facts,
        Ok(None) => {
            return Ok(Engine::cpu(
                requested,
                format!("{asked}this browser exposes no WebGPU adapter"),
                None,
            ));
        }
        Err(e) => {
            return Ok(Engine::cpu(
                requested,
                format!("{asked}the WebGPU adapter request failed: {e}"),
                None,
            ));
        }
    };
    if requested == BackendChoice::Auto
        && let Some(name) = software_rasteriser(&facts)
    {
        return Ok(Engine::cpu(requested, software_detail(&name), Some(&facts)));
    }
    let (device, setup) = match Device::wgpu_options().init_with_setup_async().await {
        Ok(started) => started,
        Err(e) => {
            return Ok(Engine::cpu(
                requested,
                format!("WebGPU failed to start: {e}"),
                Some(&facts),
            ));
        }
    };
    facts.merge_wgpu(&setup.adapter.get_info());
    let software = software_rasteriser(&facts);
    if requested == BackendChoice::Auto
        && let Some(name) = &software
    {
        // The browser's info did not tell, wgpu's does: the device stays idle.
        return Ok(Engine::cpu(requested, software_detail(name), Some(&facts)));
    }
    let limits = setup.device.limits();
    let label = facts.label();
    let detail = match (&software, requested) {
        (Some(name), _) => format!(
            "{label}, a software rasteriser ({name}), used as requested: the CPU backend is \
             faster here"
        ),
        (None, BackendChoice::WebGpu) => format!("{label}, as requested"),
        (None, _) => label.clone(),
    };
    Ok(Engine {
        device,
        backend: "webgpu",
        requested,
        detail,
        adapter: Some(label),
        software,
        max_buffer_bytes: limits
            .max_storage_buffer_binding_size
            .min(limits.max_buffer_size),
    })
}

fn software_detail(name: &str) -> String {
    format!("WebGPU adapter is a software rasteriser ({name}): the CPU backend is faster here")
}

/// The adapter the browser would give burn (`navigator.gpu.requestAdapter` with burn's
/// high-performance preference), read without creating a device; `None` without WebGPU.
/// Works in a window and in a worker (`navigator` of the global object).
async fn browser_adapter() -> Result<Option<AdapterFacts>, String> {
    let text = |e: JsValue| {
        e.as_string()
            .or_else(|| {
                e.dyn_ref::<js_sys::Error>()
                    .map(|e| String::from(e.message()))
            })
            .unwrap_or_else(|| format!("{e:?}"))
    };
    let navigator = Reflect::get(&js_sys::global(), &"navigator".into()).map_err(text)?;
    if navigator.is_undefined() || navigator.is_null() {
        return Ok(None);
    }
    let gpu = Reflect::get(&navigator, &"gpu".into()).map_err(text)?;
    if gpu.is_undefined() || gpu.is_null() {
        return Ok(None);
    }
    let request: Function = Reflect::get(&gpu, &"requestAdapter".into())
        .map_err(text)?
        .dyn_into()
        .map_err(|_| "navigator.gpu.requestAdapter is not a function".to_string())?;
    let options = Object::new();
    Reflect::set(
        &options,
        &"powerPreference".into(),
        &"high-performance".into(),
    )
    .map_err(text)?;
    let promise: Promise = request
        .call1(&gpu, &options)
        .map_err(text)?
        .dyn_into()
        .map_err(|_| "requestAdapter did not return a Promise".to_string())?;
    let adapter = JsFuture::from(promise).await.map_err(text)?;
    if adapter.is_undefined() || adapter.is_null() {
        return Ok(None);
    }
    let info = Reflect::get(&adapter, &"info".into()).map_err(text)?;
    let mut facts = if info.is_object() {
        AdapterFacts::from_info(&info)
    } else {
        AdapterFacts::default()
    };
    facts.fallback |= js_bool(&adapter, "isFallbackAdapter");
    Ok(Some(facts))
}

/// `obj[key]` as a string, empty when it is not one.
fn js_string(obj: &JsValue, key: &str) -> String {
    Reflect::get(obj, &key.into())
        .ok()
        .and_then(|v| v.as_string())
        .unwrap_or_default()
}

/// `obj[key] === true`.
fn js_bool(obj: &JsValue, key: &str) -> bool {
    Reflect::get(obj, &key.into())
        .ok()
        .and_then(|v| v.as_bool())
        .unwrap_or(false)
}

/// A device failure as the page reports it.
pub(crate) fn backend_error(e: impl std::fmt::Display) -> JsValue {
    js_error(ErrorKind::Backend, e)
}
