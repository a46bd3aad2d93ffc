// Issue 28: the operator sees the light. At 1024x768 the live panel shows a grey-level
// histogram of the image with its levels and saturated share, and the Image readiness
// light sits beside Bridge, Robot and Camera: green on the twin's default image, red with
// a plain-words reason on an overexposed one (the twin run with a cell whose camera
// response overexposes the backlight 3x). "Check light" sets the twin's camera right
// (the light turns green); a calibration started runs the check before its first move,
// and the session log holds the check's settings and statistics ahead of every move. A
// camera that cannot be set (a folder of white images, the tool clipped as well) is told
// what to change, and the calibration is refused before its first move because the
// detector cannot measure it.
import { test } from 'node:test';
import assert from 'node:assert/strict';
import path from 'node:path';
import { mkdirSync, readFileSync, rmSync, writeFileSync } from 'node:fs';
import { startBridge, launchBrowser, watchErrors, OUT_DIR, TWIN_FAST } from './lib.mjs';

const OVEREXPOSED_CELL = path.resolve('../../cells/response/ball_4mm_overexposed_3x.json');

async function operatorPage(browser, bridge) {
  const page = await browser.newPage({ viewport: { width: 1024, height: 768 } });
  const errors = watchErrors(page);
  await page.goto(`${bridge.url}#token=${bridge.token}`);
  await page.locator('#status', { hasText: 'connected' }).waitFor({ timeout: 20000 });
  return { page, errors };
}

/** The Image light's class and words once it left "wait" for `want` (ok or bad). */
async function imageLight(page, want) {
  await page.waitForFunction((want) => document.getElementById('light-image').classList.contains(want),
    want, { timeout: 60000 });
  return page.locator('#light-image .why').textContent();
}

/** True when the element is entirely inside the 1024x768 viewport at scroll 0. */
async function inView(page, selector) {
  return page.evaluate((selector) => {
    window.scrollTo(0, 0);
    const r = document.querySelector(selector).getBoundingClientRect();
    return r.width > 0 && r.height > 0 && r.top >= 0 && r.left >= 0 && r.bottom <= innerHeight && r.right <= innerWidth;
  }, selector);
}

/** Distinct colours of a canvas (a blank one has one or two). */
async function canvasColours(page, id) {
  return page.evaluate((id) => {
    const c = document.getElementById(id);
    const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
    const seen = new Set();
    for (let i = 0; i < d.length; i += 4) seen.add((d[i] << 16) | (d[i + 1] << 8) | d[i + 2]);
    return seen.size;
  }, id);
}

/** The session log's records, in file order. */
function sessionRecords(dir) {
  return readFileSync(path.join(dir, 'session.jsonl'), 'utf8').split('\n').filter(Boolean).map((l) => JSON.parse(l));
}

test('the Image light is green on the twin and the histogram fits 1024x768', { timeout: 180000 }, async () => {
  const bridge = await startBridge(['--camera-fps', '5']);
  const browser = await launchBrowser();
  try {
    const { page, errors } = await operatorPage(browser, bridge);
    const words = await imageLight(page, 'ok');
    assert.match(words, /^background at \d+ % of full scale, contrast \d+ grey levels$/);
    const caption = await page.locator('#histogram-caption').textContent();
    assert.match(caption, /^background \d+ \(brightest \d+\) · tool \d+ · 0\.0 % saturated$/);
    for (const sel of ['#light-image', '#histogram', '#btn-light-check', '#histogram-caption', '#btn-start', '#result']) {
      assert.ok(await inView(page, sel), `${sel} is in view at 1024x768`);
    }
    assert.ok(await canvasColours(page, 'histogram') > 3, 'the histogram is drawn');
    const button = await page.locator('#btn-light-check').boundingBox();
    assert.ok(button.height >= 44 && button.width >= 44, `Check light is ${button.width}x${button.height}`);
    await page.screenshot({ path: path.join(OUT_DIR, 'image-default-1024x768.png') });
    await page.click('#btn-light-check');
    await page.locator('#light-report', { hasText: 'light good' }).waitFor({ timeout: 60000 });
    const report = await page.locator('#light-report').textContent();
    assert.match(report, /exposure \d+ us, gain 0\.0, gamma off, Mono8/);
    await page.screenshot({ path: path.join(OUT_DIR, 'image-default-checked-1024x768.png') });
    assert.deepEqual(errors, []);
  } finally {
    await browser.close();
    await bridge.stop();
  }
});

test('an overexposed twin: red with what to change, set right by the check before the first move', { timeout: 300000 }, async () => {
  const sessionDir = path.join(OUT_DIR, 'session-image');
  rmSync(sessionDir, { recursive: true, force: true });
  // The integrator says the camera is linear (issue 25): the check only changes the
  // exposure, which a tone curve does not depend on, so the calibration is told it too.
  const bridge = await startBridge([...TWIN_FAST, '--camera-fps', '5', '--cell', OVEREXPOSED_CELL, '--session-dir', sessionDir,
    '--camera-response', 'linear']);
  const browser = await launchBrowser();
  try {
    const { page, errors } = await operatorPage(browser, bridge);
    const words = await imageLight(page, 'bad');
    assert.match(words, /^background saturated on \d+ % of the image: lower the exposure or the backlight$/);
    const caption = await page.locator('#histogram-caption').textContent();
    const saturated = Number(/· ([\d.]+) % saturated/.exec(caption)[1]);
    assert.ok(saturated > 50, `saturated share ${saturated} %`);
    assert.ok(await inView(page, '#light-image'), 'the Image light is in view');
    await page.screenshot({ path: path.join(OUT_DIR, 'image-overexposed-1024x768.png') });

    // Start: the check runs first; its report is in the log before any move.
    await page.click('#btn-start');
    await page.locator('#light-report', { hasText: 'light' }).waitFor({ timeout: 60000 });
    await imageLight(page, 'ok');
    await page.waitForFunction(() => /Running: move [1-9]/.test(document.getElementById('run-status').textContent),
      null, { timeout: 120000 });
    await page.screenshot({ path: path.join(OUT_DIR, 'image-overexposed-checked-1024x768.png') });
    await page.locator('#log li', { hasText: 'the detector uses the camera response it was told: linear' }).waitFor({ timeout: 1000 });
    // The first move is in the session log (written when the bridge accepted it).
    let records = [];
    for (let i = 0; i < 120 && !records.some((r) => r.msg?.op === 'move'); i++) {
      await page.waitForTimeout(500);
      records = sessionRecords(sessionDir);
    }
    await page.click('#btn-stop');
    const ops = records.map((r) => r.msg?.op);
    const check = ops.indexOf('backlight');
    const firstMove = ops.indexOf('move');
    assert.ok(check >= 0, 'the check is in the session log');
    assert.ok(firstMove > check, `the check (record ${check}) comes before the first move (record ${firstMove})`);
    const report = records[check].msg.report;
    assert.equal(report.purpose, 'calibration');
    assert.ok(report.stats_before.saturated_share > 0.5, JSON.stringify(report.stats_before));
    assert.equal(report.stats.saturated_share, 0);
    const exposure = (s) => s.features.find((f) => f.feature === 'ExposureTime').value;
    assert.ok(exposure(report.after) < exposure(report.before) / 2.5,
      `exposure ${exposure(report.before)} -> ${exposure(report.after)} us`);
    assert.deepEqual(errors, []);
  } finally {
    await browser.close();
    await bridge.stop();
  }
});

test('a white image from a camera that cannot be set: told what to change, refused before the first move', { timeout: 180000 }, async () => {
  const images = path.join(OUT_DIR, 'image-white-folder');
  rmSync(images, { recursive: true, force: true });
  mkdirSync(images, { recursive: true });
  const [w, h] = [320, 240];
  writeFileSync(path.join(images, 'white.pgm'), Buffer.concat([Buffer.from(`P5\n${w} ${h}\n255\n`), Buffer.alloc(w * h, 255)]));
  const sessionDir = path.join(OUT_DIR, 'session-image-white');
  rmSync(sessionDir, { recursive: true, force: true });
  const bridge = await startBridge(['--camera', `folder:${images}`, '--camera-fps', '5', '--session-dir', sessionDir]);
  const browser = await launchBrowser();
  try {
    const { page, errors } = await operatorPage(browser, bridge);
    const words = await imageLight(page, 'bad');
    assert.equal(words, 'background saturated on 100 % of the image: lower the exposure or the backlight');
    await page.click('#btn-start');
    await page.locator('#error', { hasText: 'the image cannot be measured' }).waitFor({ timeout: 60000 });
    assert.match(await page.locator('#error').textContent(),
      /^Calibration failed: background saturated on 100 % of the image and the image cannot be measured \(no dark object found .*\): lower the exposure or the backlight$/);
    const report = await page.locator('#light-report').textContent();
    assert.match(report, /Cannot measure: /);
    assert.match(report, /cannot be set from tcpcal/);
    assert.match(report, /lower the exposure or the backlight/);
    await page.screenshot({ path: path.join(OUT_DIR, 'image-white-refused-1024x768.png') });
    const ops = sessionRecords(sessionDir).map((r) => r.msg?.op);
    assert.ok(ops.includes('backlight'), 'the check is in the session log');
    assert.ok(!ops.includes('move'), 'no move was sent');
    // The page's own errors: none beyond what it shows the operator.
    assert.deepEqual(errors, []);
  } finally {
    await browser.close();
    await bridge.stop();
  }
});
