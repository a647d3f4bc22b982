//! The page's entry point: eframe's web runner on the canvas of `web/index.html`.

use wasm_bindgen::JsCast;

/// Id of the canvas the app draws on (`web/index.html`).
const CANVAS_ID: &str = "flot-canvas";
/// Id of the text shown until the app runs, replaced by the error if it cannot start.
const LOADING_ID: &str = "flot-loading";

/// Starts the app on the default scene in the page's canvas. Panics and
/// start-up errors go to the browser console (and the error into the page).
pub fn start() {
    // A second logger cannot be installed; the first one logs as well.
    let _ = eframe::WebLogger::init(log::LevelFilter::Warn);
    wasm_bindgen_futures::spawn_local(async {
        let document = web_sys::window()
            .and_then(|w| w.document())
            .expect("the module runs in a page with a document");
        let canvas = document
            .get_element_by_id(CANVAS_ID)
            .and_then(|e| e.dyn_into::<web_sys::HtmlCanvasElement>().ok())
            .expect("index.html has the canvas flot-canvas");
        let result = eframe::WebRunner::new()
            .start(
                canvas,
                eframe::WebOptions {
                    // As on native (see `run_app`).
                    dithering: false,
                    ..Default::default()
                },
                Box::new(|cc| {
                    super::create_app(cc, None, super::Launch::default())
                        .map(|app| Box::new(app) as Box<dyn eframe::App>)
                        .map_err(Into::into)
                }),
            )
            .await;
        if let Some(loading) = document.get_element_by_id(LOADING_ID) {
            match result {
                Ok(()) => loading.remove(),
                Err(e) => {
                    let msg = format!("flot could not start: {e:?}");
                    log::error!("{msg}");
                    loading.set_text_content(Some(&msg));
                }
            }
        }
    });
}
